"""The drivers that run a closed loop (``wipcas.sim.closedloop``) over a scenario's output grid.

``rk`` (the default): the compiled whole-run function -- ``casadi.simpleRK`` steps of length
``sim.rk_step`` accumulated with ``mapaccum`` -- called in chunks of at most
``CHUNK_BIG`` steps (so the wall-clock budget is checked every ~1 ms of work whatever the
step), with the data in NumPy buffers (``Function.buffer``, no DM round trips).  A batch
runs blocks of ``workers`` runs through the same function mapped over the block
(``map(workers, "thread", workers)``), so each run of a batch gives exactly its single-run
numbers.

``cvodes``: SUNDIALS CVODES over the output grid in a few large calls whose length adapts
to the work (cvodes's step count: about WORK_STEPS steps per call, so the budget is
checked often even for tiny tolerances, and the chunks -- hence the numbers -- do not
depend on the clock); ``sim.max_steps`` bounds the steps per output interval.  Calls break only where the right-hand side jumps: at noise
samples and at the push.

Threads: every CasADi Function a run calls is its thread's own (one FunctionBuffer per thread
for ``rk``, one cvodes integrator per thread -- ``threading.local`` -- for ``cvodes``: an
integrator's memory and its statistics are per instance), and every Function is built under
one process-wide lock (CasADi's symbolic construction is not thread-safe).  So runs on
several threads give their sequential numbers bit for bit.

Budget: ``sim.max_wall_s`` bounds the integration only.  The compilation happens before the
clock starts (it has its own timeout, ``$WIPCAS_CC_TIMEOUT``, see ``wipcas.sim.compiler``), and
the time spent building integrators or mapped functions (or waiting for another thread's
build) is not counted, so a run's outcome does not depend on a cold or warm cache.

Both: the noise is a ``numpy.random.default_rng(noise.seed)`` stream of samples at
``noise.rate_hz``, held between samples, added to the controller's measurement only; the
push adds ``push.theta_dot`` to theta_dot at ``push.t``; a fall (|theta| >= pi/2) is
located on the output grid (and interpolated between its two points); a non-finite or
huge state, an integrator failure or the exceeded budget ends the run as diverged with
its time in the message.
"""
from __future__ import annotations

import math
import threading
import time
from contextlib import contextmanager

import casadi as ca
import numpy as np

from wipcas.sim.closedloop import (CHUNK_BIG, CHUNK_SMALL, FREEZE_MARGIN, ClosedLoop, closed_loop,
                                   initial_state, pack, structure_of)
from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim.outcome import Ending, Stop
from wipcas.sim.result import SimResult
from wipcas.base.interrupt import guard, raise_if_interrupted
from wipcas.model.exported import STATE_NAMES
from wipcas.sim.scenario import CvodesMethod, IntegratorKind, Scenario

#: cvodes steps per call the chunking aims at (~10-50 ms of work)
WORK_STEPS = 2000
#: SimOptions fields that must agree within a batch (they fix the time grid).
GRID_FIELDS = ("t_end", "dt_out", "integrator", "rk_step", "max_wall_s")


#: held while CasADi Functions are built (closed loops, compiled libraries, integrators, maps)
_build_lock = threading.RLock()


class _Budget:
    """The wall-clock time a run spends integrating: building Functions is excluded."""

    def __init__(self, limit: float):
        self.limit = limit
        self.t0 = time.perf_counter()
        self.excluded = 0.0

    @contextmanager
    def building(self):
        """Build Functions under the build lock; the time (and any wait) is not counted."""
        t = time.perf_counter()
        try:
            with _build_lock:
                yield
        finally:
            self.excluded += time.perf_counter() - t

    def exceeded(self) -> bool:
        return time.perf_counter() - self.t0 - self.excluded > self.limit


# --------------------------------------------------------------------------- inputs
def noise_samples(scenario: Scenario, n_samples: int) -> np.ndarray | None:
    """(n_samples, 7) held sensor-noise samples (None without noise): sample s holds on
    [s / rate_hz, (s + 1) / rate_hz)."""
    nz = scenario.noise
    if not nz.active:
        return None
    rng = np.random.default_rng(nz.seed)
    with np.errstate(over="ignore"):       # an absurd std gives inf: the run then diverges
        return rng.standard_normal((n_samples, 7)) * np.asarray(nz.std)


def _grid(sc: Scenario) -> tuple[int, int]:
    """(n_out, steps per output interval)."""
    o = sc.sim
    return int(round(o.t_end / o.dt_out)), int(round(o.dt_out / o.rk_step))


class _Inputs:
    """U rows [noise (7), kick] of a run's steps, built chunk by chunk."""

    def __init__(self, sc: Scenario, n_steps: int):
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


# --------------------------------------------------------------------------- events
def _first_event(t, X):
    """(Stop, k) of the first fall or bad state on the grid rows, or None."""
    absX = np.abs(X)
    bad = ~(absX.max(axis=1) <= DIVERGENCE_LIMIT)          # also NaN
    fall = absX[:, 3] >= FALL_ANGLE
    kb = int(np.argmax(bad)) if bad.any() else None
    kf = int(np.argmax(fall)) if fall.any() else None
    if kf is not None and (kb is None or kf <= kb):
        return Stop.FELL, kf
    if kb is not None:
        return Stop.DIVERGED, kb
    return None


def _result(sc, t, X, D, diag_names, end: Ending, t_start) -> SimResult:
    """SimResult from the grid rows 0..end.k."""
    kind, k = end.stop, end.k
    fell = diverged = False
    t_fall = None
    if kind is Stop.FELL:
        keep = k + 1
        th_prev, th = abs(X[k - 1, 3]), abs(X[k, 3])
        frac = (FALL_ANGLE - th_prev) / max(th - th_prev, 1e-300)
        t_fall = float(t[k - 1] + min(max(frac, 0.0), 1.0) * (t[k] - t[k - 1]))
        fell = True
        message = f"fell at t = {t_fall:.3f} s (|theta| reached pi/2)"
    elif kind is Stop.DIVERGED:
        keep = k
        diverged = True
        message = (f"diverged at t = {t[k]:.3f} s "
                   f"(state not finite or above {DIVERGENCE_LIMIT:g})")
    elif kind is Stop.FAILED:
        keep = k + 1
        diverged = True
        message = end.message
    elif kind is Stop.BUDGET:
        keep = k + 1
        diverged = True
        message = (f"stopped at t = {t[k]:.3f} s: wall-clock budget sim.max_wall_s = "
                   f"{sc.sim.max_wall_s} s exceeded")
    else:
        keep = k + 1
        message = "completed"
    cols = {"t": t[:keep].copy()}
    for i, name in enumerate(STATE_NAMES):
        cols[name] = X[:keep, i].copy()
    for i, name in enumerate(diag_names):
        cols[name] = D[:keep, i].copy()
    return SimResult(cols["t"], cols, fell, t_fall, diverged, message,
                     time.perf_counter() - t_start, sc, stop=kind)


# --------------------------------------------------------------------------- entry
def run(scenarios: list[Scenario], vm: bool = False, workers: int = 1) -> list[SimResult]:
    """Simulate ``scenarios`` of one structure and one time grid on their closed loop
    (``workers`` threads for a batch; ``vm``: CasADi's virtual machine instead of the
    compiled library); one SimResult per scenario, in order."""
    if not scenarios:
        return []
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenarios[{i}] = {sc!r}: expected a Scenario")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    st = structure_of(scenarios[0])
    for i, sc in enumerate(scenarios[1:], 1):
        if structure_of(sc) != st:
            raise ValueError(f"scenarios[{i}] ({sc.name}): a batch needs one structure (controller "
                             "variant, believed actuation, fuzzy system, plant model, actuation, "
                             "trajectory kind); it differs from scenarios[0]")
        for f in GRID_FIELDS:
            if getattr(sc.sim, f) != getattr(scenarios[0].sim, f):
                raise ValueError(f"scenarios[{i}].sim.{f} = {getattr(sc.sim, f)!r} differs from "
                                 f"scenarios[0].sim.{f} = {getattr(scenarios[0].sim, f)!r}; a batch "
                                 "shares its time grid")
    rk = scenarios[0].sim.integrator is IntegratorKind.RK
    with guard():          # building (and compiling) counts as part of the run for SIGINT
        with _build_lock:  # compile now: the budget covers the integration only
            cl = closed_loop(st)
            if rk:
                cl.chunks(vm)                 # compiles (once per process and structure)
            elif not vm:
                _ = cl.compiled_cvodes        # compiles (a cached_property)
        if rk:
            return _run_fixed(cl, scenarios, vm, workers)
        return [_run_cvodes(cl, sc, vm) for sc in scenarios]


# --------------------------------------------------------------------------- fixed step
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


_callers: dict = {}


def _caller(cl: ClosedLoop, K: int, N: int, vm: bool, budget: _Budget) -> _Caller:
    """The chunk of K steps, mapped over N runs on N threads (N = 1: the chunk itself)."""
    # one buffer per thread: a FunctionBuffer holds its arguments and work memory, so two
    # threads (e.g. Dask worker threads) must not share one
    key = (cl.structure, K, N, vm, cl.compiled is None, threading.get_ident())
    caller = _callers.get(key)
    if caller is None:
        with budget.building():
            f = cl.chunks(vm)[K]
            if N > 1:
                f = f.map(N, "thread", N)
            caller = _Caller(f)
            if len(_callers) > 64:
                _callers.clear()
            _callers[key] = caller
    return caller


def _run_fixed(cl: ClosedLoop, scs: list[Scenario], vm: bool, workers: int) -> list[SimResult]:
    """Blocks of ``workers`` runs, each block one call of the chunk function mapped over its
    runs with one thread per run (a CasADi map over many runs is slow to build; a map over
    ``workers`` is cheap).  The wall-clock budget applies to each block."""
    B = min(workers, len(scs))
    out: list[SimResult] = []
    for i in range(0, len(scs), B):
        out.extend(_run_block(cl, scs[i:i + B], vm))
    return out


def _run_block(cl: ClosedLoop, scs: list[Scenario], vm: bool) -> list[SimResult]:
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
    budget = _Budget(scs[0].sim.max_wall_s)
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
                ev = _first_event(t[k_lo:k_hi + 1], X[r, k_lo:k_hi + 1])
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
    return [_result(sc, t, X[r], D[r], cl.diag_names, ends[r] or Ending(Stop.COMPLETED, n_out), t_start)
            for r, sc in enumerate(scs)]


# --------------------------------------------------------------------------- cvodes
_local = threading.local()      # .integrators: this thread's cvodes integrators


def _thread_integrators() -> dict:
    """The calling thread's integrators (freed with the thread): an integrator's memory,
    and the statistics the chunking reads, must not be shared by two threads."""
    cache = getattr(_local, "integrators", None)
    if cache is None:
        cache = _local.integrators = {}
    return cache


def _cvodes(cl: ClosedLoop, sc: Scenario, q: int, delta: float, vm: bool,
            budget: _Budget) -> ca.Function:
    """This thread's cvodes over the relative grid delta * (1..q); p = [t0, P, n]."""
    o = sc.sim
    key = (cl.structure, q, delta, o.rtol, o.atol, o.method, o.max_steps, vm)
    cache = _thread_integrators()
    F = cache.get(key)
    if F is None:
        with budget.building():
            F = _make_cvodes(cl, sc, q, delta, vm)
        if len(cache) > 64:
            cache.clear()
        cache[key] = F
    return F


def _make_cvodes(cl: ClosedLoop, sc: Scenario, q: int, delta: float, vm: bool) -> ca.Function:
    o = sc.sim
    tau = ca.SX.sym("tau")
    X = ca.SX.sym("X", cl.nx)
    p = ca.SX.sym("p", 1 + cl.layout.size + 7)
    lib = None if vm else cl.compiled_cvodes
    if lib is not None:
        tau, X, p = ca.MX.sym("tau"), ca.MX.sym("X", cl.nx), ca.MX.sym("p", 1 + cl.layout.size + 7)
        xdot = lib["rhs"](p[0] + tau, X, p[1:-7], p[-7:])
    else:
        xdot = cl.rhs_noisy(p[0] + tau, X, p[1:-7], p[-7:])
    alive = ca.logic_and(ca.fabs(X[3]) < FALL_ANGLE + FREEZE_MARGIN,
                         ca.sumsqr(X[:7]) < DIVERGENCE_LIMIT ** 2)
    # freeze once fallen or diverged: one call never grinds through a post-fall motion
    ode = ca.if_else(alive, xdot, ca.DM.zeros(cl.nx))
    opts = {"abstol": o.atol, "reltol": o.rtol, "max_num_steps": o.max_steps,
            "linear_multistep_method": o.method.value}
    if o.method is CvodesMethod.ADAMS:
        opts["nonlinear_solver_iteration"] = "functional"
    return ca.integrator("F", "cvodes", {"x": X, "t": tau, "p": p, "ode": ode}, 0.0,
                         [delta * (i + 1) for i in range(q)], opts)


def _pieces(sc: Scenario, n_out: int, r: int) -> list[int]:
    """Sub-grid indices where a cvodes call must end: noise samples and the push."""
    ends = set()
    if sc.noise.active:
        per = max(1, int(round(1.0 / (sc.noise.rate_hz * sc.sim.dt_out / r))))
        ends.update(range(per, n_out * r, per))
    if sc.push is not None:
        ends.add(int(round(sc.push.t / sc.sim.dt_out)) * r)
    ends.add(n_out * r)
    return sorted(ends)


def _run_cvodes(cl: ClosedLoop, sc: Scenario, vm: bool) -> SimResult:
    t_start = time.perf_counter()
    o = sc.sim
    n_out = int(round(o.t_end / o.dt_out))
    # sub-grid: the output grid, refined when the noise is sampled faster than it
    rate_out = 1.0 / o.dt_out
    r = max(1, int(round(sc.noise.rate_hz / rate_out))) if sc.noise.active else 1
    delta = o.dt_out / r
    t = np.arange(n_out + 1) * o.dt_out
    P = pack(sc)
    Xc = initial_state(sc)
    X = np.full((n_out + 1, 7), np.nan)
    X[0] = Xc[:7]
    states_full = [Xc]
    samples = noise_samples(sc, int(math.floor(o.t_end * sc.noise.rate_hz + 1e-9)) + 2)
    kick_i = None if sc.push is None else int(round(sc.push.t / o.dt_out)) * r

    def noise_at(time_s):
        if samples is None:
            return np.zeros(7)
        return samples[min(int(math.floor(time_s * sc.noise.rate_hz + 1e-9)), len(samples) - 1)]

    # the budget starts now: P (an LQR design, say) and the noise are set-up, not integration
    budget = _Budget(o.max_wall_s)
    end = None
    i = 0                 # sub-grid index reached
    q_pref = 64
    for stop in _pieces(sc, n_out, r):
        while i < stop and end is None:
            q = min(q_pref, stop - i)
            q = 1 << (q.bit_length() - 1)              # a power of two: few integrators
            t0 = i * delta
            F = _cvodes(cl, sc, q, delta, vm, budget)
            try:
                out = np.array(F(x0=Xc, p=np.concatenate([[t0], P, noise_at(t0)]))["xf"]).T
            except RuntimeError as err:
                raise_if_interrupted()   # a SIGINT inside the RHS is not an integrator failure
                k_last = i // r
                end = Ending(Stop.FAILED, k_last,
                             f"integrator cvodes failed between t = {t0:.3f} s and "
                             f"t = {t0 + q * delta:.3f} s: {str(err).splitlines()[-1][:200]}")
                break
            work = int(F.stats().get("nsteps", 0))
            sub = np.arange(i + 1, i + q + 1)
            on = sub % r == 0
            ks = sub[on] // r
            X[ks] = out[on, :7]
            states_full.extend(out[on])
            Xc = out[-1].copy()
            i += q
            if kick_i is not None and i == kick_i:
                Xc[6] += sc.push.theta_dot
                if i % r == 0:
                    X[i // r, 6] = Xc[6]
                    states_full[-1] = Xc.copy()
            if len(ks):
                k_lo = ks[0]
                ev = _first_event(t[k_lo:ks[-1] + 1], X[k_lo:ks[-1] + 1])
                if ev is not None:
                    end = Ending(ev[0], k_lo + ev[1])
                    break
            # chunk by work (deterministic: by cvodes's step count, not by the clock)
            q_pref = int(min(4096, max(1, q * 2 if work < WORK_STEPS // 2 else
                                        (q // 2 if work > 2 * WORK_STEPS else q))))
            if budget.exceeded() and i < n_out * r:
                end = Ending(Stop.BUDGET, i // r)
                break
        if end is not None:
            break
    if end is None:
        end = Ending(Stop.COMPLETED, n_out)
    kmax = end.k if end.stop is not Stop.DIVERGED else end.k - 1
    kmax = max(kmax, 0)
    Xs = np.array(states_full[:kmax + 1])
    tk = t[:kmax + 1]
    nk = np.stack([noise_at(x) for x in tk])
    lib = None if vm else cl.compiled_cvodes
    diag = cl.diag if lib is None else lib["diag"]
    D = np.full((n_out + 1, cl.n_diag), np.nan)
    with budget.building():
        diag_map = diag.map(kmax + 1)
    D[:kmax + 1] = np.array(diag_map(tk[None, :], Xs.T, np.tile(P[:, None], kmax + 1), nk.T)).T
    return _result(sc, t, X, D, cl.diag_names, end, t_start)
