"""Scalar metrics of one closed-loop run (written to ``metrics.json``).

``outcome`` is one of ``settled``, ``completed``, ``fell``, ``diverged``
(docs/core.md; exit codes 0, 0, 3, 4).  A run whose recorded values become
non-finite is ``diverged`` at the first such sample, even if the integrator did
not notice.  Every number is finite or ``null``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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
    if a.size:
        m = float(np.max(np.abs(a)))
        if math.isfinite(m):              # every value finite: the maximum over them all
            return m
    a = a[np.isfinite(a)]
    return _f(np.max(np.abs(a))) if a.size else None


def _all_sums_finite(values) -> bool:
    """True if a finite sum shows that every array of ``values`` is free of NaN and inf.
    Views of one float block (a dopri5 result's columns are the rows of one array) are
    summed together: the sum over their whole base covers them all (a non-finite value
    elsewhere in the base only sends the caller to its exact scan)."""
    bases = {}
    for v in values:
        b = v.base if type(v) is np.ndarray else None
        if (b is not None and type(b) is np.ndarray and b.dtype == np.float64
                and v.dtype == np.float64):
            bases[id(b)] = b
        elif not math.isfinite(float(np.add.reduce(np.asarray(v, dtype=float), axis=None))):
            return False
    return all(math.isfinite(float(np.add.reduce(b, axis=None))) for b in bases.values())


def first_nonfinite(t: np.ndarray, columns: dict) -> float | None:
    """Time of the first sample at which any column is NaN or infinite (None if none).

    Fast path: a column whose sum is finite holds no NaN or inf (either makes the sum NaN or
    inf); only when some sum is not finite (a bad value, or finite values overflowing the
    sum) are the columns scanned sample by sample, so the answer is the scan's."""
    t = np.asarray(t, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        if _all_sums_finite(columns.values()):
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


@dataclass(frozen=True)
class Reduction:
    """What the metrics read from a run's recorded rows: everything :func:`metrics_from`
    needs besides how the run ended.  :func:`reduce_columns` makes it from a result's columns;
    the dopri5 engine makes the same numbers in its C pass (``wipcas.sim.integrators.dopri5``,
    checked equal by tests/test_dopri5_fast.py), so a batch needs no columns."""

    t_last: float
    """Time of the last recorded row (s)."""
    t_bad: float | None
    """Time of the first row with a non-finite value (None if none)."""
    settle_from: float | None
    """Earliest t with every row from it on inside the settle band (None if the last is not)."""
    max_abs_theta: float | None
    """max |theta| over the finite values (rad; None if none)."""
    peak_tau_l: float | None
    """max |tau_l| over the finite values (N m)."""
    peak_tau_r: float | None
    """max |tau_r| over the finite values (N m)."""
    final: tuple
    """(x_e, y_e, phi_e, theta) of the last row (m, m, rad, rad)."""
    n_saturated: int
    """Rows with max(|tau_l|, |tau_r|) >= the torque limit (0 without a finite limit)."""

    @property
    def final_position_error(self) -> float | None:
        """hypot(x_e, y_e) of the last row (m; None if not finite)."""
        x = math.hypot(float(self.final[0]), float(self.final[1]))
        return x if math.isfinite(x) else None


def saturated_rows(tau_l, tau_r, limit: float) -> int:
    """Rows with max(|tau_l|, |tau_r|) >= ``limit`` (NaN counts as not saturated); 0 for an
    infinite limit."""
    if not math.isfinite(limit):
        return 0
    tau = np.maximum(np.abs(np.asarray(tau_l, dtype=float)), np.abs(np.asarray(tau_r, dtype=float)))
    return int(np.sum(tau >= limit))


def reduce_columns(result) -> Reduction:
    """The :class:`Reduction` of a result's columns (``t``, ``theta``, ``x_e``, ``y_e``,
    ``phi_e``, ``tau_l``, ``tau_r``; every column for the non-finite scan)."""
    c, t = result.columns, np.asarray(result.t, dtype=float)
    with np.errstate(invalid="ignore"):
        ok = ((np.abs(c["x_e"]) < POS_TOL) & (np.abs(c["y_e"]) < POS_TOL)
              & (np.abs(c["phi_e"]) < ANG_TOL) & (np.abs(c["theta"]) < ANG_TOL))
    settle_from = None
    if ok.size and ok[-1]:
        bad = np.flatnonzero(~ok)
        settle_from = float(t[0] if bad.size == 0 else t[bad[-1] + 1])
    return Reduction(
        t_last=float(t[-1]), t_bad=first_nonfinite(t, c), settle_from=settle_from,
        max_abs_theta=_maxabs(c["theta"]), peak_tau_l=_maxabs(c["tau_l"]),
        peak_tau_r=_maxabs(c["tau_r"]),
        final=tuple(float(c[k][-1]) for k in ("x_e", "y_e", "phi_e", "theta")),
        n_saturated=saturated_rows(c["tau_l"], c["tau_r"],
                                   getattr(result.scenario.controller, "torque_limit", math.inf)))


def reduction_of(result) -> Reduction:
    """The :class:`Reduction` of a result's rows: a RunSummary's own (``.reduction``), the one
    its driver made in the same pass while the result still holds those very columns
    (dopri5: ``SimResult.kept_reduction()``), else :func:`reduce_columns`; all give the same
    numbers (tests/test_dopri5_fast.py)."""
    red = getattr(result, "reduction", None)
    if red is None:
        kept = getattr(result, "kept_reduction", None)
        red = kept() if kept is not None else None
    return red if red is not None else reduce_columns(result)


def compute_metrics(result) -> dict:
    """metrics.json content for a :class:`~wipcas.sim.result.SimResult` (from
    :func:`reduction_of`)."""
    return metrics_from(result, reduction_of(result))


def metrics_from(result, red: Reduction) -> dict:
    """metrics.json content of a run from how it ended (``result``: ``scenario``, ``stop``,
    ``fell``, ``t_fall``, ``diverged``, ``message``, ``wall_time_s``) and its rows'
    :class:`Reduction`."""
    sc = result.scenario
    dwell = sc.sim.settle_dwell_s
    t_bad = red.t_bad
    settle = None
    if not (result.fell or result.diverged or t_bad is not None) and red.settle_from is not None:
        if red.t_last - red.settle_from >= dwell - 1e-9:
            settle = red.settle_from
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
        "t_last_s": _f(red.t_last),
        "outcome": outcome,
        "fell": outcome == "fell",
        "t_fall": t_fall,
        "diverged": outcome == "diverged",
        "t_diverged": (_f(t_bad) if t_bad is not None else _f(red.t_last)) if outcome == "diverged" else None,
        "message": message,
        "final_errors": {k: _f(v) for k, v in zip(("x_e", "y_e", "phi_e"), red.final[:3])},
        "final_theta": _f(red.final[3]),
        "settle_time_s": settle,
        "settle_dwell_s": dwell,
        "settle_criterion": settle_criterion(dwell),
        "max_abs_theta": red.max_abs_theta,
        "peak_torque": {"left": red.peak_tau_l, "right": red.peak_tau_r},
        "torque_limit_Nm": _f(getattr(sc.controller, "torque_limit", math.inf)),
        "wall_time_s": _f(result.wall_time_s),
    }
    # the sampled-data loop's record (wipcas.sim.sampled.SampledResult.firmware): the
    # implementation, precision, saturation count and firmware statuses (issue 17)
    out.update(getattr(result, "firmware", None) or {})
    return out
