"""``cvodes``: SUNDIALS CVODES (Adams or BDF) over the output grid.

A few large calls whose length adapts to the work (cvodes's step count: about WORK_STEPS
steps per call, so the budget is checked often even for tiny tolerances, and the chunks --
hence the numbers -- do not depend on the clock); ``sim.max_steps`` bounds the steps per
output interval.  Calls break only where the right-hand side jumps: at noise samples and
at the push.  A fall is located on the output grid (interpolated between its two points).

Threads: one integrator per thread and closed loop (``ClosedLoop.thread_cache``): an
integrator's memory and its statistics must not be shared by two threads.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wipcas.base.interrupt import raise_if_interrupted
from wipcas.base.options import Option
from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.model.params import show_value
from wipcas.sim.closedloop import FREEZE_MARGIN, ClosedLoop, initial_state, pack
from wipcas.sim.integrators.common import Budget, RawRun, first_event, noise_samples
from wipcas.sim.outcome import Ending, Stop

NAME = "cvodes"
#: cvodes steps per call the chunking aims at (~10-50 ms of work)
WORK_STEPS = 2000
#: tolerances outside these ranges are either below double precision or too loose to
#: trust a fall/divergence verdict (also used by dopri5).
RTOL_RANGE = (1e-13, 1e-3)
ATOL_RANGE = (1e-14, 1e-3)
MAX_STEPS_LIMIT = 10**9


class CvodesMethod(Option):
    """cvodes's linear multistep method: ``adams`` (default) or ``bdf`` (stiff variants)."""
    ADAMS = "adams"     # Adams-Moulton with functional iteration: fast for this non-stiff loop (default)
    BDF = "bdf"         # BDF with Newton iteration: for stiff variants


def check_tolerances(rtol: float, atol: float, what: str = "cvodes tolerance") -> None:
    """ValueError naming sim.rtol / sim.atol outside RTOL_RANGE / ATOL_RANGE."""
    for name, v, (lo, hi) in (("rtol", rtol, RTOL_RANGE), ("atol", atol, ATOL_RANGE)):
        if not lo <= v <= hi:
            raise ValueError(f"sim.{name} = {v!r}: must be from {lo:g} to {hi:g} ({what})")


def check_max_steps(max_steps) -> None:
    """ValueError naming ``sim.max_steps`` unless it is an integer from 1 to MAX_STEPS_LIMIT."""
    if (isinstance(max_steps, bool) or not isinstance(max_steps, int)
            or not 1 <= max_steps <= MAX_STEPS_LIMIT):
        raise ValueError(f"sim.max_steps = {show_value(max_steps, 60)}: must be an integer "
                         f"from 1 to {MAX_STEPS_LIMIT:.0e}")


@dataclass(frozen=True)
class Options:
    """Options of ``cvodes`` (validated at construction)."""

    method: CvodesMethod = CvodesMethod.ADAMS
    """Linear multistep method."""
    rtol: float = 1e-6
    """Relative tolerance."""
    atol: float = 1e-8
    """Absolute tolerance."""
    max_steps: int = 100000
    """Step budget per output interval."""

    def __post_init__(self):
        object.__setattr__(self, "method", CvodesMethod.parse(self.method, "sim.method"))
        check_max_steps(self.max_steps)
        check_tolerances(self.rtol, self.atol)

    @classmethod
    def from_sim(cls, sim) -> "Options":
        """The cvodes options of a scenario's ``[sim]`` (method, rtol, atol, max_steps)."""
        return cls(sim.method, sim.rtol, sim.atol, sim.max_steps)


def prepare(cl: ClosedLoop, vm: bool) -> None:
    """Compile (a cached_property of the closed loop) what ``run`` calls."""
    if not vm:
        _ = cl.compiled_cvodes


def run(cl: ClosedLoop, scs: list, vm: bool, workers: int) -> list[RawRun]:
    """The driver of the registry: each scenario integrated by cvodes on the loop ``cl``
    (``vm``: CasADi's virtual machine; ``workers`` is not used), one RawRun each."""
    return [_run_cvodes(cl, sc, vm) for sc in scs]


def _cvodes(cl: ClosedLoop, sc, q: int, delta: float, vm: bool,
            budget: Budget) -> ca.Function:
    """This thread's cvodes over the relative grid delta * (1..q); p = [t0, P, n]."""
    o = sc.sim
    key = (q, delta, o.rtol, o.atol, o.method, o.max_steps, vm)
    cache = cl.thread_cache("cvodes")       # this thread's, owned by the closed loop
    F = cache.get(key)
    if F is None:
        with budget.building():
            F = _make_cvodes(cl, sc, q, delta, vm)
        if len(cache) > 64:
            cache.clear()
        cache[key] = F
    return F


def _make_cvodes(cl: ClosedLoop, sc, q: int, delta: float, vm: bool) -> ca.Function:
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


def _pieces(sc, n_out: int, r: int) -> list[int]:
    """Sub-grid indices where a cvodes call must end: noise samples and the push."""
    ends = set()
    if sc.noise.active:
        per = max(1, int(round(1.0 / (sc.noise.rate_hz * sc.sim.dt_out / r))))
        ends.update(range(per, n_out * r, per))
    if sc.push is not None:
        ends.add(int(round(sc.push.t / sc.sim.dt_out)) * r)
    ends.add(n_out * r)
    return sorted(ends)


def _run_cvodes(cl: ClosedLoop, sc, vm: bool) -> RawRun:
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
    budget = Budget(o.max_wall_s)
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
                ev = first_event(t[k_lo:ks[-1] + 1], X[k_lo:ks[-1] + 1])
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
    return RawRun(t, X, D, cl.diag_names, end, t_start)
