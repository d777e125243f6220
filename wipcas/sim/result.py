"""The result of a simulation (:func:`wipcas.sim.run.simulate`), shaped like python-control's
``TimeResponseData``: ``.t``, ``.states``, ``.plot()``, plus the columns and metrics."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wipcas.model.exported import STATE_NAMES
from wipcas.sim.outcome import Stop
from wipcas.sim.scenario import Scenario


@dataclass
class SimResult:
    """One run: the output grid ``t``, every recorded column by name (states, references,
    controller signals, torques, true f and g), how it stopped (``stop``, with ``fell``,
    ``t_fall``, ``diverged`` and ``message`` spelled out), the wall time of the integration,
    and the scenario.  ``metrics["outcome"]`` is the verdict (:class:`~wipcas.sim.outcome.Outcome`)."""

    t: np.ndarray
    columns: dict            # name -> array over t
    fell: bool
    t_fall: float | None
    diverged: bool
    message: str
    wall_time_s: float
    scenario: Scenario = field(repr=False)
    stop: Stop = Stop.COMPLETED

    @property
    def states(self) -> np.ndarray:
        """(N, 7) plant states on ``t``, columns in the order of ``STATE_NAMES``."""
        return np.column_stack([np.asarray(self.columns[n], dtype=float) for n in STATE_NAMES])

    @property
    def metrics(self) -> dict:
        """The scalar metrics of the run, as written to metrics.json (``outcome`` etc.)."""
        from wipcas.sim.metrics import compute_metrics
        return compute_metrics(self)

    def plot(self) -> dict:
        """The run's figures, {name: matplotlib Figure}: those of the controller's family
        (``ControllerFamily.figures``; see ``wipcas.plots.figures.plot_all``)."""
        from wipcas.plots.figures import plot_all
        return plot_all(self.columns, self.metrics, self.scenario.controller.family.figures)
