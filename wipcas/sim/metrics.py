"""Scalar metrics of one closed-loop run (written to ``metrics.json``).

``outcome`` is one of ``settled``, ``completed``, ``fell``, ``diverged``
(docs/core.md; exit codes 0, 0, 3, 4).  A run whose recorded values become
non-finite is ``diverged`` at the first such sample, even if the integrator did
not notice.  Every number is finite or ``null``.
"""
from __future__ import annotations

import math

import numpy as np

from wipcas.sim.outcome import OUTCOMES, Outcome, verdict

#: Settling band of ``settle_time_s``: |x_e|, |y_e| < POS_TOL m and |phi_e|, |theta| < ANG_TOL rad.
POS_TOL = 0.02
ANG_TOL = 0.02



def settle_criterion(dwell: float) -> str:
    """The settling rule of ``settle_time_s`` in words (metrics.json, comparison.md)."""
    return (f"|x_e|,|y_e| < {POS_TOL} m and |phi_e|,|theta| < {ANG_TOL} rad "
            "at every sample from this time to the end of the run, and the run "
            f"lasts at least settle_dwell_s = {dwell:g} s after it")


def settle_time(t: np.ndarray, ok: np.ndarray, dwell: float = 0.0) -> float | None:
    """Earliest t_s such that ``ok`` holds at every sample from t_s to the end of the run
    and the run lasts at least ``dwell`` s after t_s; None otherwise (also if it does not
    hold at the last sample).  With ``dwell`` > 0 a run that merely happens to end inside
    the band is not settled."""
    t = np.asarray(t, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    ts = float(t[0] if bad.size == 0 else t[bad[-1] + 1])
    return ts if float(t[-1]) - ts >= dwell - 1e-9 else None


def _f(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError, OverflowError):
        return None
    return x if math.isfinite(x) else None


def _maxabs(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return _f(np.max(np.abs(a))) if a.size else None


def first_nonfinite(t: np.ndarray, columns: dict) -> float | None:
    """Time of the first sample at which any column is NaN or infinite (None if none).

    Fast path: a column whose sum is finite holds no NaN or inf (either makes the sum NaN or
    inf); only when some sum is not finite (a bad value, or finite values overflowing the
    sum) are the columns scanned sample by sample, so the answer is the scan's."""
    t = np.asarray(t, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        if all(math.isfinite(float(np.add.reduce(np.asarray(v, dtype=float), axis=None)))
               for v in columns.values()):
            return None
    first = None
    for name, v in columns.items():
        v = np.asarray(v, dtype=float)
        if v.shape != t.shape:
            continue
        idx = np.flatnonzero(~np.isfinite(v))
        if idx.size and (first is None or idx[0] < first):
            first = int(idx[0])
    return None if first is None else _f(t[first])


def outcome_of(result, settle: float | None, t_bad: float | None) -> tuple[Outcome, str]:
    """(Outcome, message) of a run (:func:`wipcas.sim.outcome.verdict`)."""
    nonfinite_first = t_bad is not None and not (
        result.fell and result.t_fall is not None and result.t_fall <= t_bad)
    out = verdict(result.stop, settle is not None, nonfinite_first)
    if out is Outcome.DIVERGED and nonfinite_first and not result.diverged:
        return out, (f"diverged at t = {t_bad:.3f} s (recorded values not finite: "
                     "NaN or inf in the states, torques or diagnostics)")
    return out, result.message


def compute_metrics(result) -> dict:
    """metrics.json content for a :class:`~wipcas.sim.result.SimResult`."""
    c, t = result.columns, np.asarray(result.t, dtype=float)
    sc = result.scenario
    dwell = sc.sim.settle_dwell_s
    with np.errstate(invalid="ignore"):
        ok = ((np.abs(c["x_e"]) < POS_TOL) & (np.abs(c["y_e"]) < POS_TOL)
              & (np.abs(c["phi_e"]) < ANG_TOL) & (np.abs(c["theta"]) < ANG_TOL))
    t_bad = first_nonfinite(t, c)
    settle = (None if (result.fell or result.diverged or t_bad is not None)
              else settle_time(t, ok, dwell))
    verdict_, message = outcome_of(result, settle, t_bad)
    outcome = verdict_.value
    t_fall = _f(result.t_fall) if verdict_ is Outcome.FELL else None
    out = {
        "scenario": sc.name,
        "variant": sc.controller.variant,
        "vehicle_model": sc.vehicle_model.value,
        "trajectory": sc.trajectory.kind.value,
        "integrator": sc.sim.integrator.value,
        "t_end_requested_s": sc.sim.t_end,
        "t_last_s": _f(t[-1]),
        "outcome": outcome,
        "fell": outcome == "fell",
        "t_fall": t_fall,
        "diverged": outcome == "diverged",
        "t_diverged": (_f(t_bad) if t_bad is not None else _f(t[-1])) if outcome == "diverged" else None,
        "message": message,
        "final_errors": {k: _f(c[k][-1]) for k in ("x_e", "y_e", "phi_e")},
        "final_theta": _f(c["theta"][-1]),
        "settle_time_s": settle,
        "settle_dwell_s": dwell,
        "settle_criterion": settle_criterion(dwell),
        "max_abs_theta": _maxabs(c["theta"]),
        "peak_torque": {"left": _maxabs(c["tau_l"]), "right": _maxabs(c["tau_r"])},
        "torque_limit_Nm": _f(getattr(sc.controller, "torque_limit", math.inf)),
        "wall_time_s": _f(result.wall_time_s),
    }
    # the sampled-data loop's record (wipcas.sim.sampled.SampledResult.firmware): the
    # implementation, precision, saturation count and firmware statuses (issue 17)
    out.update(getattr(result, "firmware", None) or {})
    return out
