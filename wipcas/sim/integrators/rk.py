"""``rk``: fixed-step classical RK4 (``casadi.simpleRK``), compiled.

Where a C compiler is found, the runs go through the ``rk`` library (:mod:`rk_c`): the
closed loop's RK4 step (``ClosedLoop.step``, CasADi's C) called step after step in C, one
call per run, and a batch's runs four at a time per thread through the step's lane-wise
twin (:mod:`lanes_c`), each run equal to its single run bit for bit and to the CasADi
chunks' run bit for bit (the same step function, libm; :func:`build_engine`).

Otherwise (no compiler, or ``vm``) the whole-run function -- steps of length
``sim.rk_step`` accumulated with ``mapaccum`` -- is called in chunks of at most
``CHUNK_BIG`` steps (so the wall-clock budget is checked every ~1 ms of work whatever the
step), with the data in NumPy buffers (``Function.buffer``, no DM round trips).  A batch
runs blocks of ``workers`` runs through the same function mapped over the block
(``map(workers, "thread", workers)``), so each run of a batch gives exactly its single-run
numbers.  A fall (|theta| >= pi/2) is located on the output grid (interpolated between its
two points by the result assembly).

Threads: one FunctionBuffer per thread and closed loop (``ClosedLoop.thread_cache``).
"""
from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim.closedloop import CHUNK_BIG, CHUNK_SMALL, ClosedLoop, initial_state, pack
from wipcas.sim.integrators.common import Budget, RawRun, first_event, noise_samples
from wipcas.sim.outcome import Ending, Stop

NAME = "rk"


@dataclass(frozen=True)
class Options:
    """Options of ``rk`` (validated at construction)."""

    rk_step: float
    """Fixed step, s (must divide dt_out)."""
    dt_out: float
    """Output grid step, s."""

    def __post_init__(self):
        n = self.dt_out / self.rk_step
        if abs(n - round(n)) > 1e-9 * n:
            raise ValueError(f"sim.rk_step = {self.rk_step}: must divide sim.dt_out = {self.dt_out}")

    @classmethod
    def from_sim(cls, sim) -> "Options":
        """The rk options of a scenario's ``[sim]`` (rk_step, dt_out)."""
        return cls(sim.rk_step, sim.dt_out)


def prepare(cl: ClosedLoop, vm: bool) -> None:
    """Build (and compile, once per process and structure) what ``run`` calls."""
    if vm or engine(cl) is None:
        cl.chunks(vm)


def run(cl: ClosedLoop, scs: list, vm: bool, workers: int) -> list[RawRun]:
    """The driver of the registry: the scenarios (one structure, one grid) through the
    ``rk`` library (or, with ``vm`` or without a compiler, the whole-run RK4 function of
    ``cl``) on ``workers`` threads, one RawRun each."""
    eng = None if vm else engine(cl)
    if eng is not None:
        return run_compiled(cl, eng, scs, workers)
    return _run_fixed(cl, scs, vm, workers)


# --------------------------------------------------------------------------- the library
_vp = ctypes.c_void_p
_ll = ctypes.c_longlong


class _Rk(ctypes.Structure):
    # rk_c.SOURCE's wip_rk_t (pointers as addresses)
    _fields_ = [("P", _vp), ("Z0", _vp), ("n_out", ctypes.c_int), ("m", ctypes.c_int),
                ("total", _ll), ("noise", _vp), ("n_samples", _ll), ("m_noise", _ll),
                ("kick_step", _ll), ("kick", ctypes.c_double), ("max_wall_s", ctypes.c_double),
                ("fall_angle", ctypes.c_double), ("div_limit", ctypes.c_double),
                ("X", _vp), ("D", _vp), ("info", _vp)]


SYMBOLS = ("wip_rk_run", "wip_rk_batch", "wip_rk_sizes")
#: rk_c's stop codes
_STOPS = {0: Stop.COMPLETED, 1: Stop.FELL, 2: Stop.DIVERGED, 4: Stop.BUDGET}


class Engine:
    """The compiled ``rk`` library of one closed loop (owned by it: ``ClosedLoop.engine``)."""

    def __init__(self, cl: ClosedLoop, lib, lanes: bool):
        self.lib, self.lanes = lib, lanes
        lib.wip_rk_run.argtypes = [ctypes.POINTER(_Rk)]
        lib.wip_rk_run.restype = ctypes.c_int
        lib.wip_rk_batch.argtypes = [ctypes.POINTER(_Rk), ctypes.c_int, ctypes.c_int]
        lib.wip_rk_batch.restype = ctypes.c_int
        sizes = (ctypes.c_int * 4)()
        lib.wip_rk_sizes(sizes)
        want = (1 + cl.nx, cl.layout.size, cl.n_diag, ctypes.sizeof(_Rk))
        if tuple(sizes) != want:
            raise RuntimeError(f"rk library sizes {list(sizes)} do not match the closed loop {want}")


def build_engine(cl: ClosedLoop, lanes: bool = True) -> Engine | None:
    """Generate, compile (through the compile cache) and load the ``rk`` library; None
    without a C compiler.  ``lanes=False``: without the step's lane-wise twin (a batch
    thread runs one run at a time).  The library keeps libm (no libmvec, unlike dopri5's):
    a fixed 10 ms RK4 step is unstable where the loop is fast (a fall from 1.2 rad: a
    rounding difference of 1e-15 at 0.05 s grows to 0.4 at 0.2 s), so another rounding of
    sin and cos would move such a run's fall by rows; with libm it gives the CasADi chunks'
    numbers bit for bit."""
    from wipcas.sim.compiler import compiled_native
    from wipcas.sim.integrators import dopri5, lanes_c, rk_c
    step = cl.step
    twin = None
    if lanes:
        name4 = step.name() + "_lanes"
        try:
            twin = (name4, lanes_c.source(step, name4, attributes="WIP_RK_TWIN ",
                                          in_pointers=True, out_pointers=True))
        except lanes_c.Unsupported:
            pass
    extra = rk_c.source(step.name(), 1 + cl.nx, cl.layout.size, cl.n_diag, twin)
    # no clones: the scalar step once, the twin once for AVX2 (rk_c: the compile time)
    lib = compiled_native([step], cl.tag + "_rk4", extra, SYMBOLS, dopri5.library_filter(False))
    return None if lib is None else Engine(cl, lib, twin is not None)


def engine(cl: ClosedLoop) -> Engine | None:
    """The compiled ``rk`` engine of ``cl`` (built once and kept by it), or None."""
    return cl.engine("rk4", build_engine)


class _Job:
    """One run's inputs and outputs (``s``: its wip_rk_t), kept alive while C reads and
    writes them."""

    def __init__(self, sc, nd: int):
        n_out, m = _grid(sc)
        inp = _Inputs(sc, n_out * m + 1)
        self.sc = sc
        self.P = np.ascontiguousarray(pack(sc), dtype=float)
        self.Z0 = np.ascontiguousarray(np.concatenate([[0.0], initial_state(sc)]), dtype=float)
        self.noise = None if inp.samples is None else np.ascontiguousarray(inp.samples)
        self.X, self.D = np.empty((n_out + 1, 7)), np.empty((n_out + 1, nd))
        self.info = np.zeros(2)
        self.s = _Rk(self.P.ctypes.data, self.Z0.ctypes.data, n_out, m, n_out * m + 1,
                     None if self.noise is None else self.noise.ctypes.data,
                     0 if self.noise is None else len(self.noise), inp.m_noise,
                     -1 if inp.kick_step is None else inp.kick_step, inp.kick,
                     sc.sim.max_wall_s, FALL_ANGLE, DIVERGENCE_LIMIT, self.X.ctypes.data,
                     self.D.ctypes.data, self.info.ctypes.data)


def run_compiled(cl: ClosedLoop, eng: Engine, scs: list, workers: int) -> list[RawRun]:
    """The runs (one grid) through the ``rk`` library: one call (``wip_rk_run``) for a single
    run, one ``wip_rk_batch`` on ``workers`` threads for several (ctypes releases the GIL)."""
    t_start = time.perf_counter()
    jobs = [_Job(sc, cl.n_diag) for sc in scs]
    if len(jobs) == 1:
        eng.lib.wip_rk_run(ctypes.byref(jobs[0].s))
    else:
        # the copies in the array point at the jobs' buffers: the outputs land there
        eng.lib.wip_rk_batch((_Rk * len(jobs))(*[j.s for j in jobs]), len(jobs),
                             max(1, int(workers)))
    t = np.arange(_grid(scs[0])[0] + 1) * scs[0].sim.dt_out
    out = []
    for j in jobs:
        if j.info[0] < 0:               # the run's work memory (rk_c): never a silent result
            raise MemoryError(f"scenario {j.sc.name!r}: the rk library could not allocate its "
                              "work memory for the run")
        stop, k = _STOPS[int(j.info[0])], int(j.info[1])
        out.append(RawRun(t, j.X, j.D, cl.diag_names, Ending(stop, k), t_start))
    return out


def _grid(sc) -> tuple[int, int]:
    """(n_out, steps per output interval)."""
    o = sc.sim
    return int(round(o.t_end / o.dt_out)), int(round(o.dt_out / o.rk_step))


class _Inputs:
    """U rows [noise (7), kick] of a run's steps, built chunk by chunk."""

    def __init__(self, sc, n_steps: int):
        h = sc.sim.rk_step
        self.m_noise = max(1, int(round(1.0 / (sc.noise.rate_hz * h))))
        self.samples = noise_samples(sc, n_steps // self.m_noise + 1)
        self.kick_step = None if sc.push is None else int(round(sc.push.t / h)) - 1
        self.kick = 0.0 if sc.push is None else sc.push.theta_dot

    def block(self, j0: int, K: int, out: np.ndarray) -> None:
        out.fill(0.0)
        if self.samples is not None:
            idx = np.minimum((j0 + np.arange(K)) // self.m_noise, len(self.samples) - 1)
            out[:, :7] = self.samples[idx]
        if self.kick_step is not None and j0 <= self.kick_step < j0 + K:
            out[self.kick_step - j0, 7] = self.kick



class _Caller:
    """A chunk function (optionally mapped over N runs) with NumPy buffers."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.buf, self.ev = f.buffer()

    def __call__(self, Z, P, U, Zs, Ds):
        for i, a in enumerate((Z, P, U)):
            self.buf.set_arg(i, memoryview(a))
        self.buf.set_res(0, memoryview(Zs))
        self.buf.set_res(1, memoryview(Ds))
        self.ev()


def _caller(cl: ClosedLoop, K: int, N: int, vm: bool, budget: Budget) -> _Caller:
    """The chunk of K steps, mapped over N runs on N threads (N = 1: the chunk itself)."""
    # one buffer per thread: a FunctionBuffer holds its arguments and work memory, so two
    # threads (e.g. Dask worker threads) must not share one; the closed loop owns them
    callers = cl.thread_cache("rk_callers")
    key = (K, N, vm, cl.compiled is None)
    caller = callers.get(key)
    if caller is None:
        with budget.building():
            f = cl.chunks(vm)[K]
            if N > 1:
                f = f.map(N, "thread", N)
            caller = _Caller(f)
            callers[key] = caller
    return caller


def _run_fixed(cl: ClosedLoop, scs: list, vm: bool, workers: int) -> list[RawRun]:
    """Blocks of ``workers`` runs, each block one call of the chunk function mapped over its
    runs with one thread per run (a CasADi map over many runs is slow to build; a map over
    ``workers`` is cheap).  The wall-clock budget applies to each block."""
    B = min(workers, len(scs))
    out: list[RawRun] = []
    for i in range(0, len(scs), B):
        out.extend(_run_block(cl, scs[i:i + B], vm))
    return out


def _run_block(cl: ClosedLoop, scs: list, vm: bool) -> list[RawRun]:
    t_start = time.perf_counter()
    N = len(scs)
    n_out, m = _grid(scs[0])
    n_steps = n_out * m
    total = n_steps + 1               # one more step gives the diagnostics at t_end
    nz, nd = 1 + cl.nx, cl.n_diag
    t = np.arange(n_out + 1) * scs[0].sim.dt_out
    P = np.ascontiguousarray(np.stack([pack(sc) for sc in scs]))
    Z = np.zeros((N, nz))
    Z[:, 1:] = np.stack([initial_state(sc) for sc in scs])
    # every row a result keeps is written below (rows after its end are never read)
    X = np.empty((N, n_out + 1, 7))
    D = np.empty((N, n_out + 1, nd))
    X[:, 0] = Z[:, 1:8]
    inputs = [_Inputs(sc, total) for sc in scs]
    ends: list = [None] * N            # (kind, k) once a run has ended
    need = [total] * N                 # steps needed for the rows a run keeps
    bufs = {}
    # the budget starts now: P (an LQR design, say) and the noise are set-up, not integration
    budget = Budget(scs[0].sim.max_wall_s)
    j = 0
    while j < min(total, max(need)):
        K = CHUNK_BIG if total - j >= CHUNK_BIG else CHUNK_SMALL
        if K not in bufs:
            bufs[K] = (np.empty((N, K, 8)), np.empty((N, K, nz)), np.empty((N, K, nd)))
        U, Zs, Ds = bufs[K]
        for r in range(N):
            inputs[r].block(j, K, U[r])
        _caller(cl, K, N, vm, budget)(Z, P, U, Zs, Ds)
        # grid point k: the state after step k*m - 1, the diagnostics at the start of step k*m
        first = (j + m) // m                       # first k with k*m - 1 >= j
        last = min((j + K) // m, n_out)
        if last >= first:
            X[:, first:last + 1] = Zs[:, first * m - 1 - j:last * m - j:m, 1:8]
        first_d = (j + m - 1) // m
        last_d = min((j + K - 1) // m, n_out)
        if last_d >= first_d:
            D[:, first_d:last_d + 1] = Ds[:, first_d * m - j:last_d * m - j + 1:m]
        k_lo, k_hi = j // m + 1, min((j + K) // m, n_out)
        Z = np.ascontiguousarray(Zs[:, K - 1])
        j += K
        for r in range(N):
            if ends[r] is None and k_hi >= k_lo:
                ev = first_event(t[k_lo:k_hi + 1], X[r, k_lo:k_hi + 1])
                if ev is not None:
                    ends[r] = Ending(ev[0], k_lo + ev[1])
                    need[r] = (k_lo + ev[1]) * m + 1
        if budget.exceeded() and j < min(total, max(need)):
            k_last = min((j - 1) // m, n_out)
            for r in range(N):
                if ends[r] is None or need[r] > j:
                    ends[r] = (Ending(Stop.BUDGET, k_last) if ends[r] is None or ends[r].k > k_last
                               else ends[r])
                    need[r] = 0
            break
    return [RawRun(t, X[r], D[r], cl.diag_names, ends[r] or Ending(Stop.COMPLETED, n_out), t_start)
            for r in range(N)]


