"""A batch of runs of one scenario, and the row of ``runs.csv`` / ``roa.csv`` of each run.

:func:`run_chunk` is the unit of work every backend (local or Dask) executes: it
is a plain function of picklable arguments, so a chunk gives the same rows on any
machine.  Each worker builds (or loads from its cache) the closed loop itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from wipcas.sim.run import simulate_batch
from wipcas.studies.sampling import RunPoint, apply_point
from wipcas.sim.scenario import Scenario

#: The columns of a row after the varied quantities (issue 8, section 3).
RESULT_COLUMNS = ("outcome", "settle_time_s", "t_fall_s", "max_abs_theta", "peak_torque",
                  "final_position_error")


@dataclass(frozen=True)
class Batch:
    """The runs' common part: the base scenario and the study-wide overrides."""

    base: Scenario
    torque_limit: float | None = None
    """N*m per wheel for every run (None: the base scenario's)."""
    noise: object = None
    """Sensor noise for every run (None: the base scenario's); its seed is set per run."""

    def scenario(self, point: RunPoint) -> Scenario:
        """The plain scenario of one run (what ``wipcas mc --export-run`` writes)."""
        return apply_point(self.base, point, self.torque_limit, self.noise)


def _number(x) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def row(point: RunPoint, result) -> dict:
    """The row of one run: ``run``, the varied quantities, then RESULT_COLUMNS."""
    m = result.metrics
    c = result.columns
    peaks = [v for v in m["peak_torque"].values() if v is not None]
    return {
        "run": point.index,
        **point.as_dict(),
        "outcome": m["outcome"],
        "settle_time_s": m["settle_time_s"],
        "t_fall_s": m["t_fall"],
        "max_abs_theta": m["max_abs_theta"],
        "peak_torque": max(peaks) if peaks else None,
        "final_position_error": _number(math.hypot(float(c["x_e"][-1]), float(c["y_e"][-1]))),
    }


def run_chunk(batch: Batch, points: list[RunPoint]) -> list[dict]:
    """Simulate the runs of ``points`` together (one ``simulate_batch``; each of its results
    equals the run's own ``simulate``) and return their rows, in the order of ``points``.
    Parallelism is the backend's: one chunk runs on one thread."""
    results = simulate_batch([batch.scenario(p) for p in points])
    return [row(p, r) for p, r in zip(points, results)]
