"""A batch of runs of one scenario, and the row of ``runs.csv`` / ``roa.csv`` of each run.

:func:`run_chunk` is the unit of work every backend (local or Dask) executes: it
is a plain function of picklable arguments, so a chunk gives the same rows on any
machine.  Each worker builds (or loads from its cache) the closed loop itself.  With
``[controller] implementation = "firmware"`` the batch carries the firmware's C (a
:class:`~wipcas.sim.sampled.FirmwareKit`, written once in the parent) and each worker
compiles it through its compile cache (:mod:`wipcas.sim.sampled`).
"""
from __future__ import annotations

from dataclasses import dataclass

from wipcas.sim.metrics import reduction_of
from wipcas.sim.run import simulate_batch
from wipcas.studies.sampling import RunPoint, apply_point
from wipcas.sim.scenario import Implementation, Scenario

#: The columns of a row after the varied quantities (issue 8, section 3).
#: ``n_saturated``: controller samples with a clipped torque (firmware: its own counter,
#: ``wip_ctx.n_saturated``, over the 1 kHz samples; model: output-grid samples with a torque
#: at the limit); ``n_status``: non-OK firmware statuses (model: 0) -- issue 17.
#: ``peak_current_A`` ([motors]) and ``max_abs_err_theta`` ([sensors]: the estimate's
#: largest tilt error, rad) are empty for runs without them (issue 16).
RESULT_COLUMNS = ("outcome", "settle_time_s", "t_fall_s", "max_abs_theta", "peak_torque",
                  "final_position_error", "peak_current_A", "max_abs_err_theta",
                  "n_saturated", "n_status")


@dataclass(frozen=True)
class Batch:
    """The runs' common part: the base scenario and the study-wide overrides."""

    base: Scenario
    torque_limit: float | None = None
    """N*m per wheel for every run (None: the base scenario's)."""
    noise: object = None
    """Sensor noise for every run (None: the base scenario's); its seed is set per run."""
    kit: object = None
    """The firmware's C (``implementation = "firmware"``; None: written from ``base``)."""

    def __post_init__(self):
        if self.kit is None and self.base.implementation is Implementation.FIRMWARE:
            from wipcas.sim import sampled
            object.__setattr__(self, "kit", sampled.kit_for(self.base))

    def scenario(self, point: RunPoint) -> Scenario:
        """The plain scenario of one run (what ``wipcas mc --export-run`` writes)."""
        return apply_point(self.base, point, self.torque_limit, self.noise)


def row(point: RunPoint, result) -> dict:
    """The row of one run (a SimResult, a SampledResult or a RunSummary): ``run``, the
    varied quantities, then RESULT_COLUMNS."""
    red = reduction_of(result)
    m = result.metrics          # a SampledResult's include the firmware's own counters
    peaks = [v for v in m["peak_torque"].values() if v is not None]
    return {
        "run": point.index,
        **point.as_dict(),
        "outcome": m["outcome"],
        "settle_time_s": m["settle_time_s"],
        "t_fall_s": m["t_fall"],
        "max_abs_theta": m["max_abs_theta"],
        "peak_torque": max(peaks) if peaks else None,
        "final_position_error": red.final_position_error,
        "peak_current_A": m.get("peak_current_A"),
        "max_abs_err_theta": m.get("max_abs_err_theta"),
        "n_saturated": m.get("n_saturated", red.n_saturated),
        "n_status": m.get("n_status", 0),
    }


def run_chunk(batch: Batch, points: list[RunPoint]) -> list[dict]:
    """Simulate the runs of ``points`` together (one ``simulate_batch``; each of its results
    equals the run's own ``simulate``) and return their rows, in the order of ``points``.
    Parallelism is the backend's: one chunk runs on one thread."""
    scenarios = [batch.scenario(p) for p in points]
    if batch.base.implementation is Implementation.FIRMWARE or batch.base.sampled:
        from wipcas.sim import sampled      # (the sampled-data loop: imported only for it)
        results = [sampled.simulate_sampled(sc, kit=batch.kit, diagnostics=False)
                   for sc in scenarios]
    else:
        results = simulate_batch(scenarios, summaries=True)
    return [row(p, r) for p, r in zip(points, results)]
