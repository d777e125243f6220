"""Where the chunks of a batch run: this machine (default) or a Dask distributed cluster.

    backend = make_backend(workers=K, scheduler=None | "tcp://HOST:PORT")
    results = backend.map(fn, tasks, on_done)     # results in the order of tasks

``fn`` is called as ``fn(*task)``; each task is a tuple of picklable arguments.
``on_done(i, result)`` is called as each task finishes (in completion order), for
progress reports.  The results do not depend on the backend: a chunk's rows are a
pure function of its arguments (see :mod:`wipcas.batch`).
"""
from __future__ import annotations

import multiprocessing
import os
import re
from concurrent.futures import ProcessPoolExecutor, as_completed

from .errors import UsageError

_ADDRESS = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s/]+(:\d+)?/?$")


class BackendError(UsageError):
    """A backend cannot be set up (bad --workers or --scheduler, unreachable scheduler)."""


class LocalBackend:
    """``workers`` processes on this machine (1: in this process, no pool)."""

    def __init__(self, workers: int):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise BackendError(f"--workers = {workers!r}: must be an integer >= 1")
        self.workers = workers

    @property
    def name(self) -> str:
        return f"local ({self.workers} process{'es' if self.workers > 1 else ''})"

    @property
    def n_workers(self) -> int:
        return self.workers

    def map(self, fn, tasks, on_done=None) -> list:
        out = [None] * len(tasks)
        if self.workers == 1 or len(tasks) <= 1:
            for i, task in enumerate(tasks):
                out[i] = fn(*task)
                if on_done:
                    on_done(i, out[i])
            return out
        # The first task runs here, before the pool forks: the closed loop it builds (and
        # compiles, on a cold cache) is then inherited by every worker instead of being
        # built once per worker.
        out[0] = fn(*tasks[0])
        if on_done:
            on_done(0, out[0])
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with ProcessPoolExecutor(max_workers=min(self.workers, len(tasks) - 1), mp_context=ctx) as pool:
            futures = {pool.submit(fn, *task): i for i, task in enumerate(tasks) if i > 0}
            try:
                for fut in as_completed(futures):
                    i = futures[fut]
                    out[i] = fut.result()
                    if on_done:
                        on_done(i, out[i])
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        return out

    def close(self) -> None:
        pass


class DaskBackend:
    """A running Dask distributed cluster (``dask scheduler`` + ``dask worker``)."""

    def __init__(self, address: str, timeout_s: float = 10.0):
        if not isinstance(address, str) or not _ADDRESS.match(address):
            raise BackendError(f"--scheduler = {address!r}: must be a Dask scheduler address "
                               "such as tcp://HOST:8786")
        try:
            from distributed import Client
        except ImportError:
            raise BackendError("--scheduler needs the Dask extra: pip install 'wipcas[cluster]' "
                               "(dask and distributed)") from None
        self.address = address
        self._name = None
        try:
            self.client = Client(address, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError) as err:
            raise BackendError(f"--scheduler = {address}: cannot connect to a Dask scheduler "
                               f"within {timeout_s:g} s ({type(err).__name__}: {err})") from None

    @property
    def n_workers(self) -> int:
        return max(1, sum(w.get("nthreads", 1) for w in
                          self.client.scheduler_info().get("workers", {}).values()))

    def _describe(self) -> str:
        return f"dask {self.address} ({self.n_workers} worker threads)"

    @property
    def name(self) -> str:
        """The cluster as the last ``map`` found it (also after ``close``)."""
        return self._name or self._describe()

    def map(self, fn, tasks, on_done=None) -> list:
        from distributed import as_completed as dask_completed
        self._name = self._describe()
        futures = [self.client.submit(fn, *task, pure=False) for task in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(tasks)
        try:
            for fut in dask_completed(futures):
                i = index[fut.key]
                out[i] = fut.result()
                if on_done:
                    on_done(i, out[i])
        except BaseException:
            self.client.cancel(futures)
            raise
        return out

    def close(self) -> None:
        self.client.close()


def make_backend(workers: int | None = None, scheduler: str | None = None):
    """The Dask backend if ``scheduler`` is given, else ``workers`` local processes
    (default: the number of CPUs)."""
    if scheduler is not None:
        if workers is not None:
            raise BackendError("--workers and --scheduler exclude each other: the cluster's "
                               "workers are set when they are started (`dask worker --nworkers`)")
        return DaskBackend(scheduler)
    return LocalBackend((os.cpu_count() or 1) if workers is None else workers)


def chunks(items: list, n_workers: int, per_worker: int = 4, max_size: int = 200) -> list[list]:
    """Split ``items`` into consecutive chunks: about ``per_worker`` chunks per worker,
    none larger than ``max_size``.  The split changes no result, only the scheduling."""
    if not items:
        return []
    size = max(1, min(max_size, -(-len(items) // (per_worker * max(1, n_workers)))))
    return [items[i:i + size] for i in range(0, len(items), size)]
