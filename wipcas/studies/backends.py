"""Where the chunks of a batch run: this machine (default) or a Dask distributed cluster.

    backend = make_backend(workers=K, scheduler=None | "tcp://HOST:PORT")
    results = backend.map(fn, tasks, on_done)     # results in the order of tasks

``fn`` is called as ``fn(*task)``; each task is a tuple of picklable arguments.
``on_done(i, result)`` is called as each task finishes (in completion order), for
progress reports.  The results do not depend on the backend: a chunk's rows are a
pure function of its arguments (see :mod:`wipcas.studies.batch`).

Faults end in bounded time.  A local worker process that dies (``kill -9``, the
out-of-memory killer) has its unfinished chunks resubmitted once to a fresh pool
(same results, as a chunk is a pure function of its arguments); a second death, a
Dask cluster that makes no progress for ``progress_timeout_s`` (all workers gone) or a
scheduler lost mid-study raise :class:`WorkersLost`, which carries the results finished
so far.  Local workers die with their parent (``PR_SET_PDEATHSIG`` on Linux, and killed
on every exception path: SIGINT, SIGTERM, SIGHUP), so no worker outlives ``wipcas``.
"""
from __future__ import annotations

import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from wipcas.base.errors import UsageError
from wipcas.base.interrupt import deferred

_ADDRESS = re.compile(r"^tcp://[^\s/:]+(:\d+)?/?$")
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")
#: schemes Dask knows but wipcas does not set up (why, for the message)
_UNSUPPORTED = {"tls": "needs TLS certificates, which wipcas does not configure",
                "ucx": "needs UCX networking (ucx-py), which wipcas does not install",
                "inproc": "is a scheduler inside one process, not one to connect to"}
#: A local worker's death is survived this many times (its chunks go to a fresh pool).
LOCAL_RESTARTS = 1


class BackendError(UsageError):
    """A backend cannot be set up (bad --workers or --scheduler, unreachable scheduler)."""


class WorkersLost(RuntimeError):
    """The study lost its workers or its scheduler: ``results`` is the list of the tasks'
    results with ``None`` for those not finished (exit code 69, a *partial* study)."""

    def __init__(self, message: str, results: list):
        super().__init__(message)
        self.results = results

    @property
    def n_done(self) -> int:
        """Tasks finished."""
        return sum(r is not None for r in self.results)


def _die_with_parent(parent: int) -> None:
    """Worker initializer: be killed when the parent dies (Linux ``PR_SET_PDEATHSIG``);
    leave SIGINT and SIGHUP (a terminal's, sent to the whole group) to the parent, which
    then ends the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)     # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:          # the parent died before prctl took effect
        os._exit(1)


def _end_pool(pool: ProcessPoolExecutor, procs: list) -> None:
    """Kill a pool's worker processes (they compute pure results: nothing to save) and reap them."""
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(5)
        except (OSError, ValueError, AssertionError):
            pass


#: how long :func:`_death` waits for a reaped worker's exit code to show
EXIT_CODE_WAIT_S = 1.0


def _exit_codes(procs: list) -> list:
    """The workers' exit codes, once known.  The pool's manager thread reaps its broken
    workers while :func:`_end_pool` joins them here: of two threads in waitpid, one gets the
    status and the other ECHILD, and the status shows in ``exitcode`` only once the first has
    stored it (a message said "died" instead of "was killed by SIGKILL"): wait a moment."""
    deadline = time.monotonic() + EXIT_CODE_WAIT_S
    while True:
        codes = [p.exitcode for p in procs]
        if None not in codes or time.monotonic() > deadline:
            return codes
        time.sleep(0.01)


def _death(procs: list) -> str:
    codes = [c for c in _exit_codes(procs) if c is not None and c != 0]
    # the pool ends the survivors with SIGTERM (and _end_pool with SIGKILL): a SIGKILL is
    # the likelier cause (the out-of-memory killer's signal), then anything else
    codes.sort(key=lambda c: (c != -signal.SIGKILL, c == -signal.SIGTERM))
    if codes and codes[0] < 0:
        try:
            return f"was killed by {signal.Signals(-codes[0]).name}"
        except ValueError:
            return f"was killed by signal {-codes[0]}"
    return f"exited with status {codes[0]}" if codes else "died"


class _Meanwhile:
    """A backend's one-shot job for this process while its workers compute (:meth:`meanwhile`)."""

    _meanwhile = None

    def meanwhile(self, job) -> None:
        """Run ``job()`` once in this process while the workers compute the next map's tasks
        (what the results will need next, e.g. importing the figure module): it then costs no
        wall time of its own.  Not run when there are no workers (the map runs here).  An
        Exception from it is ignored (whoever needs its work redoes it and reports there); a
        stopping signal during it is held until it ends (:func:`~wipcas.base.interrupt.deferred`)
        and then ends the map as anywhere else."""
        self._meanwhile = job

    def _run_meanwhile(self) -> None:
        job, self._meanwhile = self._meanwhile, None
        if job is not None:
            # a signal waits for the job's end (an import cut in half can abort the
            # interpreter at exit), then ends the map as anywhere else
            with deferred():
                try:
                    job()
                except Exception:             # noqa: BLE001  (redone, and reported, later)
                    pass


class LocalBackend(_Meanwhile):
    """``workers`` processes on this machine (1: in this process, no pool)."""

    def __init__(self, workers: int):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise BackendError(f"--workers = {workers!r}: must be an integer >= 1")
        self.workers = workers

    @property
    def name(self) -> str:
        """The backend as summary.json reports it, e.g. ``local (2 processes)``."""
        return f"local ({self.workers} process{'es' if self.workers > 1 else ''})"

    @property
    def n_workers(self) -> int:
        """Number of worker processes."""
        return self.workers

    def map(self, fn, tasks, on_done=None) -> list:
        """``[fn(*task) for task in tasks]`` in ``workers`` processes, in order
        (``on_done(i, result)`` as each finishes); a task whose worker died is run again in a
        fresh pool once, WorkersLost if it dies again."""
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
        pending = list(range(1, len(tasks)))
        for attempt in range(LOCAL_RESTARTS + 1):
            how = self._pool_map(fn, tasks, pending, out, on_done)
            if how is None:
                return out
            pending = [i for i in pending if out[i] is None]
        times = "twice" if LOCAL_RESTARTS == 1 else f"{LOCAL_RESTARTS + 1} times"
        raise WorkersLost(f"a local worker process {how} (out of memory?), {times}", out)

    def _pool_map(self, fn, tasks, pending, out, on_done):
        """Run ``tasks[i]`` for ``i`` in ``pending`` in a fresh pool, filling ``out``; None
        when all finished, else how a worker died (the pool broke)."""
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        pool = ProcessPoolExecutor(max_workers=min(self.workers, len(pending)), mp_context=ctx,
                                   initializer=_die_with_parent, initargs=(os.getpid(),))
        procs, finished = [], False
        try:
            futures = {}
            for i in pending:
                futures[pool.submit(fn, *tasks[i])] = i
                procs = procs or list((getattr(pool, "_processes", None) or {}).values())
            self._run_meanwhile()            # the workers are forked and busy
            for fut in as_completed(futures):
                i = futures[fut]
                out[i] = fut.result()
                if on_done:
                    on_done(i, out[i])
            finished = True
        except BrokenProcessPool:    # a worker died (also while the chunks were submitted)
            pass
        finally:
            if finished:
                pool.shutdown(wait=True)
            else:                    # a signal, a broken pool, an error: no worker survives
                procs = procs or list((getattr(pool, "_processes", None) or {}).values())
                _end_pool(pool, procs)
        return None if finished else _death(procs)

    def close(self) -> None:
        """Nothing to release: each map's pool is shut down when it ends."""
        pass


def _quiet_logs() -> None:
    """distributed logs a lost scheduler or a bad peer on stderr, beside wipcas's own one
    line that says the same: keep only its critical messages."""
    import logging
    for name in ["distributed", *[n for n in logging.root.manager.loggerDict
                                  if n.startswith("distributed.")]]:
        logging.getLogger(name).setLevel(logging.CRITICAL)


class DaskBackend(_Meanwhile):
    """A running Dask distributed cluster (``dask scheduler`` + ``dask worker``).

    ``timeout_s`` bounds the connection (also to a listener that accepts and says nothing);
    ``progress_timeout_s`` bounds a study that makes no progress (no chunk finished for
    that long: all workers gone), which then raises :class:`WorkersLost`."""

    def __init__(self, address: str, timeout_s: float = 10.0, progress_timeout_s: float = 120.0):
        if not isinstance(address, str) or not _ADDRESS.match(address):
            scheme = _SCHEME.match(address).group(1).lower() if isinstance(address, str) \
                and _SCHEME.match(address) else None
            why = (f": {scheme}:// {_UNSUPPORTED[scheme]}; " if scheme in _UNSUPPORTED else ": ")
            raise BackendError(f"--scheduler = {address!r}{why}must be a Dask scheduler address "
                               "such as tcp://HOST:8786")
        if not (isinstance(progress_timeout_s, (int, float)) and not isinstance(progress_timeout_s, bool)
                and 0 < progress_timeout_s < float("inf")):
            raise BackendError(f"--dask-timeout = {progress_timeout_s!r}: must be a number of "
                               "seconds > 0")
        try:
            from distributed import Client
        except ImportError:
            raise BackendError("--scheduler needs the Dask extra: pip install 'wipcas[cluster]' "
                               "(dask and distributed)") from None
        _quiet_logs()
        self.address = address
        self.progress_timeout_s = float(progress_timeout_s)
        self._name = None
        self.client = self._connect(Client, address, timeout_s)

    @staticmethod
    def _connect(Client, address: str, timeout_s: float):
        """A Client within ``timeout_s`` (a watchdog: distributed's own timeout does not cover
        a listener that accepts and then says nothing), or BackendError."""
        box = {}

        def connect():
            try:
                box["client"] = Client(address, timeout=f"{timeout_s}s")
            except Exception as err:     # OSError, TimeoutError, and garbage from a non-Dask peer
                box["error"] = err

        worker = threading.Thread(target=connect, name="wipcas-dask-connect", daemon=True)
        worker.start()
        worker.join(timeout_s + 0.5)
        if "client" in box:
            return box["client"]
        err = box.get("error")
        if err is None:
            why = "no answer"
        elif isinstance(err, (OSError, TimeoutError)):
            why = " ".join(f"{type(err).__name__}: {err}".split())[:200]
        else:                                # it answered, but not as a Dask scheduler
            why = f"the peer is not a Dask scheduler ({type(err).__name__})"
        raise BackendError(f"--scheduler = {address}: cannot connect to a Dask scheduler "
                           f"within {timeout_s:g} s ({why})")

    @property
    def n_workers(self) -> int:
        """Worker threads of the cluster now (WorkersLost if the scheduler is gone)."""
        try:
            info = self.client.scheduler_info()
        except Exception as err:              # the scheduler went away after connecting
            raise WorkersLost(f"lost the Dask scheduler {self.address} "
                              f"({type(err).__name__})", []) from None
        return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def _describe(self) -> str:
        return f"dask {self.address} ({self.n_workers} worker threads)"

    @property
    def name(self) -> str:
        """The cluster as the last ``map`` found it (also after ``close``)."""
        if self._name is None:
            try:
                return self._describe()
            except WorkersLost:
                return f"dask {self.address} (lost)"
        return self._name

    def map(self, fn, tasks, on_done=None) -> list:
        """``[fn(*task) for task in tasks]`` on the cluster, in order (``on_done(i, result)``
        as each finishes); WorkersLost with the results so far when no task finishes within
        the progress timeout or the scheduler is lost."""
        from concurrent.futures import CancelledError

        from distributed import KilledWorker, wait
        self._name = self._describe()
        out = [None] * len(tasks)
        futures = []
        try:
            futures = [self.client.submit(fn, *task, pure=False) for task in tasks]
            self._run_meanwhile()
            index = {f.key: i for i, f in enumerate(futures)}
            pending = set(futures)
            while pending:
                try:
                    done, pending = wait(pending, timeout=self.progress_timeout_s,
                                         return_when="FIRST_COMPLETED")
                except TimeoutError:
                    raise WorkersLost(f"the Dask cluster {self.address} finished no chunk for "
                                      f"--dask-timeout = {self.progress_timeout_s:g} s (no "
                                      "workers left?)", out) from None
                for fut in done:
                    i = index[fut.key]
                    out[i] = fut.result()
                    if on_done:
                        on_done(i, out[i])
        except (OSError, TimeoutError, KilledWorker, CancelledError) as err:
            # CommClosedError (an OSError): the scheduler went away; KilledWorker: the
            # workers running a chunk kept dying; cancelled: the scheduler forgot the futures
            self._cancel(futures)
            if isinstance(err, KilledWorker):
                why = "the workers that ran a chunk kept dying (KilledWorker)"
            elif isinstance(err, CancelledError):
                why = "the connection to the scheduler was lost"
            else:
                why = f"{type(err).__name__}: {' '.join(str(err).split())[:120]}"
            raise WorkersLost(f"lost the Dask scheduler or its workers at {self.address} "
                              f"({why})", out) from None
        except BaseException:               # a signal, no progress, an error of the task itself
            self._cancel(futures)
            raise
        return out

    def _cancel(self, futures) -> None:
        try:
            self.client.cancel(futures, asynchronous=False) if futures else None
        except Exception:                  # the scheduler may be gone: nothing to cancel
            pass

    def close(self) -> None:
        """Close the client (best effort: the scheduler may be gone)."""
        try:
            self.client.close(timeout=5)
        except Exception:                  # a lost scheduler: closing is best effort
            pass


def make_backend(workers: int | None = None, scheduler: str | None = None,
                 dask_timeout: float = 120.0):
    """The Dask backend if ``scheduler`` is given (``dask_timeout``: the longest wait for
    progress), else ``workers`` local processes (default: the number of CPUs)."""
    if scheduler is not None:
        if workers is not None:
            raise BackendError("--workers and --scheduler exclude each other: the cluster's "
                               "workers are set when they are started (`dask worker --nworkers`)")
        return DaskBackend(scheduler, progress_timeout_s=dask_timeout)
    return LocalBackend((os.cpu_count() or 1) if workers is None else workers)


def chunks(items: list, n_workers: int, max_size: int = 200, min_size: int = 16) -> list[list]:
    """Split ``items`` into consecutive chunks by *factoring* (Hummel, Schonberg and Flynn,
    CACM 1992): rounds of ``n_workers`` chunks, each half of what is left shared among the
    workers (at most ``max_size``, at least ``min_size``, the last one the rest).  The chunks
    shrink towards the end, so a worker slowed by another process (``wipcas mc``'s parent
    imports matplotlib while the workers run) hands the last runs to the others instead of
    finishing its equal share alone: measured with equal chunks of 125, one worker ended
    0.29 s after the other.  The split changes no result, only the scheduling."""
    n, w, out, i = len(items), max(1, n_workers), [], 0
    while i < n:
        size = max(min_size, min(max_size, -(-(n - i) // (2 * w))))
        for _ in range(w):
            if i < n:
                out.append(items[i:i + size])
                i += size
    return out
