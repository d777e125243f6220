"""Running scenarios through the integrator registry (:mod:`wipcas.sim.integrators`) and
assembling their results.

:func:`run` checks a batch (one structure, one time grid), builds and compiles the
closed loop and what its integrator calls before the budget's clock starts, lets the
driver named by ``sim.integrator`` run, and turns each driver's :class:`RawRun` into a
:class:`~wipcas.sim.result.SimResult` (:func:`result_of`: the rows a result keeps, the
fall time, the message).

Threads: every CasADi Function a run calls is its thread's own (the drivers keep their
buffers and integrators in ``ClosedLoop.thread_cache``), and every Function is built under
one process-wide lock (CasADi's symbolic construction is not thread-safe).  So runs on
several threads give their sequential numbers bit for bit.  The budget, the noise stream
and the grid events are :mod:`wipcas.sim.integrators.common`.
"""
from __future__ import annotations

import time

from wipcas.base.interrupt import guard
from wipcas.model.exported import STATE_NAMES
from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim import integrators
from wipcas.sim.closedloop import closed_loop, structure_of
from wipcas.sim.integrators.common import RawRun, build_lock, first_event, noise_samples
from wipcas.sim.outcome import Ending, Stop
from wipcas.sim.result import SimResult
from wipcas.sim.scenario import Scenario

#: SimOptions fields that must agree within a batch (they fix the time grid).
GRID_FIELDS = ("t_end", "dt_out", "integrator", "rk_step", "max_wall_s")
#: old private names (tests)
_first_event = first_event
__all__ = ["run", "result_of", "noise_samples", "GRID_FIELDS", "Ending"]


def result_of(sc, raw: RawRun) -> SimResult:
    """SimResult from a driver's grid rows 0..ending.k (a fall not located by the driver is
    interpolated between its two grid points)."""
    t, X, D, diag_names, end, t_start = raw.t, raw.X, raw.D, raw.diag_names, raw.ending, raw.t_start
    kind, k = end.stop, end.k
    fell = diverged = False
    t_fall = None
    if kind is Stop.FELL:
        keep = k + 1
        if raw.t_fall is not None:
            t_fall = float(raw.t_fall)
        else:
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
    drv = integrators.driver(scenarios[0].sim.integrator)
    with guard():          # building (and compiling) counts as part of the run for SIGINT
        with build_lock:   # compile now: the budget covers the integration only
            cl = closed_loop(st)
            drv.prepare(cl, vm)               # compiles (once per process and structure)
        raws = drv.run(cl, scenarios, vm, workers)
        return [result_of(sc, raw) for sc, raw in zip(scenarios, raws)]


