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
from wipcas.sim.integrators.common import RawRun, build_lock, first_event, kept_rows, noise_samples
from wipcas.sim.outcome import Ending, Stop
from wipcas.sim.result import RunSummary, SimResult
from wipcas.sim.scenario import Scenario

#: SimOptions fields that must agree within a batch (they fix the time grid).
GRID_FIELDS = ("t_end", "dt_out", "integrator", "rk_step", "max_wall_s")
#: old private names (tests)
_first_event = first_event
__all__ = ["run", "result_of", "summary_of", "ending_of", "noise_samples", "GRID_FIELDS", "Ending"]


def ending_of(sc, raw: RawRun) -> tuple:
    """(rows kept, fell, t_fall, diverged, message) of a driver's run (a fall not located by
    the driver is interpolated between its two grid points)."""
    t, end = raw.t, raw.ending
    kind, k = end.stop, end.k
    keep = kept_rows(end)
    fell = diverged = False
    t_fall = None
    if kind is Stop.FELL:
        if raw.t_fall is not None:
            t_fall = float(raw.t_fall)
        else:
            rows = (raw.X[k - 1, 3], raw.X[k, 3]) if raw.X is not None else raw.stats["theta_last_rows"]
            th_prev, th = abs(rows[0]), abs(rows[1])
            frac = (FALL_ANGLE - th_prev) / max(th - th_prev, 1e-300)
            t_fall = float(t[k - 1] + min(max(frac, 0.0), 1.0) * (t[k] - t[k - 1]))
        fell = True
        message = f"fell at t = {t_fall:.3f} s (|theta| reached pi/2)"
    elif kind is Stop.DIVERGED:
        diverged = True
        message = (f"diverged at t = {t[k]:.3f} s "
                   f"(state not finite or above {DIVERGENCE_LIMIT:g})")
    elif kind is Stop.FAILED:
        diverged = True
        message = end.message
    elif kind is Stop.BUDGET:
        diverged = True
        message = (f"stopped at t = {t[k]:.3f} s: wall-clock budget sim.max_wall_s = "
                   f"{sc.sim.max_wall_s} s exceeded")
    else:
        message = "completed"
    return keep, fell, t_fall, diverged, message


def result_of(sc, raw: RawRun) -> SimResult:
    """SimResult from a driver's grid rows 0..ending.k (see :func:`ending_of`)."""
    keep, fell, t_fall, diverged, message = ending_of(sc, raw)
    t, X, D = raw.t, raw.X, raw.D
    if raw.owned:              # the run's own arrays (dopri5: one read-only block, a row each)
        cols = {"t": t[:keep]}
        cols.update(zip(STATE_NAMES, X[:keep].T))
        cols.update(zip(raw.diag_names, D[:keep].T))
    else:
        cols = {"t": t[:keep].copy()}
        for i, name in enumerate(STATE_NAMES):
            cols[name] = X[:keep, i].copy()
        for i, name in enumerate(raw.diag_names):
            cols[name] = D[:keep, i].copy()
    res = SimResult(cols["t"], cols, fell, t_fall, diverged, message,
                    time.perf_counter() - raw.t_start, sc, stop=raw.ending.stop)
    if raw.owned and raw.reduction is not None:     # the driver reduced exactly these rows
        res.keep_reduction(raw.reduction)
    return res


def summary_of(sc, raw: RawRun) -> RunSummary:
    """RunSummary from a driver's run: its ending and the reduction the driver made (else
    the reduction of the result's columns)."""
    if raw.reduction is None:
        return RunSummary.of(result_of(sc, raw))
    keep, fell, t_fall, diverged, message = ending_of(sc, raw)
    return RunSummary(fell, t_fall, diverged, message, time.perf_counter() - raw.t_start, sc,
                      raw.ending.stop, raw.reduction)


# --------------------------------------------------------------------------- entry
def run(scenarios: list[Scenario], vm: bool = False, workers: int = 1,
        summaries: bool = False) -> list:
    """Simulate ``scenarios`` of one structure and one time grid on their closed loop
    (``workers`` threads for a batch; ``vm``: CasADi's virtual machine instead of the
    compiled library); one SimResult per scenario, in order.  ``summaries=True``: one
    :class:`~wipcas.sim.result.RunSummary` each instead (no columns; a driver with
    ``SUMMARIES`` -- dopri5 -- then writes no grid columns at all)."""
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
        if summaries and getattr(drv, "SUMMARIES", False):
            raws = drv.run(cl, scenarios, vm, workers, outputs=False)
            return [summary_of(sc, raw) for sc, raw in zip(scenarios, raws)]
        raws = drv.run(cl, scenarios, vm, workers)
        results = [result_of(sc, raw) for sc, raw in zip(scenarios, raws)]
        return [RunSummary.of(r) for r in results] if summaries else results


