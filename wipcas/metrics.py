"""Scalar metrics of one closed-loop run (written to ``metrics.json``)."""
from __future__ import annotations

import math

import numpy as np

#: Settling band of ``settle_time_s``: |x_e|, |y_e| < POS_TOL m and |phi_e|, |theta| < ANG_TOL rad.
POS_TOL = 0.02
ANG_TOL = 0.02


def settle_time(t: np.ndarray, ok: np.ndarray) -> float | None:
    """Earliest t from which ``ok`` holds at every later sample to the end; None if
    it does not hold at the last sample."""
    ok = np.asarray(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def compute_metrics(result) -> dict:
    """metrics.json content for a :class:`~wipcas.closedloop.SimResult`."""
    c, t = result.columns, result.t
    sc = result.scenario
    ok = ((np.abs(c["x_e"]) < POS_TOL) & (np.abs(c["y_e"]) < POS_TOL)
          & (np.abs(c["phi_e"]) < ANG_TOL) & (np.abs(c["theta"]) < ANG_TOL))
    settle = None if (result.fell or result.diverged) else settle_time(t, ok)
    return {
        "scenario": sc.name,
        "variant": sc.controller.variant.value,
        "vehicle_model": sc.vehicle_model.value,
        "trajectory": sc.trajectory.kind.value,
        "integrator": sc.sim.integrator.value,
        "t_end_requested_s": sc.sim.t_end,
        "t_last_s": float(t[-1]),
        "fell": bool(result.fell),
        "t_fall": None if result.t_fall is None else float(result.t_fall),
        "diverged": bool(result.diverged),
        "message": result.message,
        "final_errors": {k: _f(c[k][-1]) for k in ("x_e", "y_e", "phi_e")},
        "final_theta": _f(c["theta"][-1]),
        "settle_time_s": settle,
        "settle_criterion": (f"|x_e|,|y_e| < {POS_TOL} m and |phi_e|,|theta| < {ANG_TOL} rad "
                             "from this time to the end of the run"),
        "max_abs_theta": _f(np.max(np.abs(c["theta"]))),
        "peak_torque": {"left": _f(np.max(np.abs(c["tau_l"]))),
                        "right": _f(np.max(np.abs(c["tau_r"])))},
        "wall_time_s": float(result.wall_time_s),
    }
