"""The result of a simulation (:func:`wipcas.sim.run.simulate`), shaped like python-control's
``TimeResponseData``: ``.t``, ``.states``, ``.plot()``, plus the columns and metrics."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wipcas.model.exported import STATE_NAMES
from wipcas.sim.scenario import Scenario


@dataclass
class SimResult:
    t: np.ndarray
    columns: dict            # name -> array over t
    fell: bool
    t_fall: float | None
    diverged: bool
    message: str
    wall_time_s: float
    scenario: Scenario = field(repr=False)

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
        """The run's figures, {name: matplotlib Figure} (see ``wipcas.plots.figures.plot_all``)."""
        from wipcas.model.params import Params
        from wipcas.plots.figures import plot_all
        return plot_all(self.columns, {**self.metrics,
                                       "paper_vehicle": self.scenario.vehicle == Params.paper()})
