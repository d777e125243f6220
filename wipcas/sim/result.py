"""The result of a simulation (:func:`wipcas.sim.run.simulate`), shaped like python-control's
``TimeResponseData``: ``.t``, ``.states``, ``.plot()``, plus the columns and metrics."""
from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np

from wipcas.model.exported import STATE_NAMES
from wipcas.sim.outcome import Stop
from wipcas.sim.scenario import Scenario


#: units of SimResult.columns (units of the printed figures' axes); s is theta' + c theta (+ c_v e_v)
COLUMN_UNITS = {
    "t": "s", "x": "m", "y": "m", "phi": "rad", "theta": "rad", "v": "m/s", "omega": "rad/s",
    "theta_dot": "rad/s", "x_d": "m", "y_d": "m", "phi_d": "rad", "v_d": "m/s",
    "omega_d": "rad/s", "v_d_dot": "m/s^2", "omega_d_dot": "rad/s^2", "x_e": "m", "y_e": "m",
    "phi_e": "rad", "v_c": "m/s", "omega_c": "rad/s", "e_v": "m/s", "e_omega": "rad/s",
    "s": "rad/s", "v_c_dot": "m/s^2", "omega_c_dot": "rad/s^2",
    "tau_v": "N m", "tau_omega": "N m", "tau_l": "N m", "tau_r": "N m", "u_theta": "N m",
    "u_v": "N m",
    "f_omega": "rad/s^2", "fhat_omega": "rad/s^2", "g_omega": "rad/(N m s^2)",
    "ghat_omega": "rad/(N m s^2)", "f_v": "m/s^2", "fhat_v": "m/s^2", "g_v": "m/(N m s^2)",
    "ghat_v": "m/(N m s^2)", "f_theta": "rad/s^2", "fhat_theta": "rad/s^2",
    "g_theta": "rad/(N m s^2)", "ghat_theta": "rad/(N m s^2)", "f_s": "1/s^2", "fhat_s": "1/s^2",
    "g_s": "1/(N m s^2)", "ghat_s": "1/(N m s^2)",
    # the sensor loop (issue 16): raw sensors, duties, currents, commanded torques
    "gyro_x": "rad/s", "gyro_y": "rad/s", "gyro_z": "rad/s", "accel_x": "m/s^2",
    "accel_y": "m/s^2", "accel_z": "m/s^2", "enc_l": "counts", "enc_r": "counts",
    "duty_l": "1", "duty_r": "1", "i_l": "A", "i_r": "A", "tau_cmd_l": "N m", "tau_cmd_r": "N m",
    **{f"{n}_hat": u for n, u in zip(("x", "y", "phi", "theta", "v", "omega", "theta_dot"),
                                     ("m", "m", "rad", "rad", "m/s", "rad/s", "rad/s"))},
    **{f"err_{n}": u for n, u in zip(("x", "y", "phi", "theta", "v", "omega", "theta_dot"),
                                     ("m", "m", "rad", "rad", "m/s", "rad/s", "rad/s"))},
}

_WRITEABLE = operator.attrgetter("flags.writeable")

PANDAS_MISSING = ("SimResult.to_pandas() needs pandas, which is optional: "
                  "pip install 'wipcas[pandas]' (or pip install pandas)")


@dataclass
class SimResult:
    """One run: the output grid ``t``, every recorded column by name (states, references,
    controller signals, torques, true f and g), how it stopped (``stop``, with ``fell``,
    ``t_fall``, ``diverged`` and ``message`` spelled out), the wall time of the integration,
    and the scenario.  ``metrics["outcome"]`` is the verdict (:class:`~wipcas.sim.outcome.Outcome`).

    A dopri5 result's columns are read-only views of its run's one output block (no copy
    per column); ``np.array(result.columns[name])`` gives a writeable copy."""

    t: np.ndarray
    columns: dict            # name -> array over t
    fell: bool
    t_fall: float | None
    diverged: bool
    message: str
    wall_time_s: float
    scenario: Scenario = field(repr=False)
    stop: Stop = Stop.COMPLETED
    _reduced: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def keep_reduction(self, reduction) -> None:
        """Keep the driver's :class:`~wipcas.sim.metrics.Reduction` of the columns (dopri5's
        C pass), for :attr:`metrics` to use while the result still holds exactly those
        columns, read-only (see :meth:`kept_reduction`)."""
        cols = self.columns
        self._reduced = (reduction, cols, tuple(cols), tuple(cols.values()), self.t, self.scenario)

    def kept_reduction(self):
        """The kept Reduction if it is still that of the columns: the same ``t``, scenario
        and column dict holding the same arrays, none of them writeable (a dopri5 result's
        columns are read-only views of its run's block); else None (the metrics then reduce
        the columns as they are)."""
        kept = self._reduced
        if kept is None:
            return None
        red, cols, names, arrays, t, sc = kept
        c = self.columns
        if c is not cols or self.t is not t or self.scenario is not sc or len(c) != len(names):
            return None
        if tuple(c) != names or not all(map(operator.is_, c.values(), arrays)):
            return None
        if any(map(_WRITEABLE, arrays)):
            return None
        return red

    @property
    def states(self) -> np.ndarray:
        """(N, 7) plant states on ``t``, columns in the order of ``STATE_NAMES``."""
        return np.column_stack([np.asarray(self.columns[n], dtype=float) for n in STATE_NAMES])

    @property
    def metrics(self) -> dict:
        """The scalar metrics of the run, as written to metrics.json (``outcome`` etc.)."""
        from wipcas.sim.metrics import compute_metrics
        return compute_metrics(self)

    def to_pandas(self):
        """The columns as a ``pandas.DataFrame`` (one row per output time, column ``t`` in s),
        with the unit of every column in ``df.attrs["units"]`` ({name: unit}; None where a
        column has no unit listed) and the run's metrics in ``df.attrs["metrics"]``, as
        python-control's ``TimeResponseData.to_pandas`` does.  pandas is optional
        (the ``pandas`` extra): ImportError with the install line if it is missing."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(PANDAS_MISSING) from None
        df = pd.DataFrame({k: np.asarray(v) for k, v in self.columns.items()})
        df.attrs["units"] = {k: COLUMN_UNITS.get(k) for k in df.columns}
        df.attrs["metrics"] = self.metrics
        return df

    def plot(self) -> dict:
        """The run's figures, {name: matplotlib Figure}: those of the controller's family
        (``ControllerFamily.figures``; see ``wipcas.plots.figures.plot_all``); titled with the
        paper's figure numbers only for a run of the paper's vehicle."""
        from wipcas.model.params import Params
        from wipcas.plots.figures import plot_all
        return plot_all(self.columns, {**self.metrics,
                                       "paper_vehicle": self.scenario.vehicle == Params.paper()},
                        self.scenario.controller.family.figures)


@dataclass
class RunSummary:
    """A run without its columns (what a Monte Carlo row needs): how it stopped, as in
    :class:`SimResult`, and the :class:`~wipcas.sim.metrics.Reduction` of its rows.
    ``metrics`` equals ``compute_metrics`` of the run's SimResult (tests/test_dopri5_fast.py).
    Made by ``simulate_batch(..., summaries=True)``."""

    fell: bool
    t_fall: float | None
    diverged: bool
    message: str
    wall_time_s: float
    scenario: Scenario = field(repr=False)
    stop: Stop = Stop.COMPLETED
    reduction: object = None
    firmware: dict | None = None
    """The sampled-data loop's record (as ``SampledResult.firmware``), if any."""

    @classmethod
    def of(cls, result) -> "RunSummary":
        """The summary of a full result (SimResult or SampledResult): its columns reduced."""
        from wipcas.sim.metrics import reduce_columns
        return cls(result.fell, result.t_fall, result.diverged, result.message,
                   result.wall_time_s, result.scenario, result.stop, reduce_columns(result),
                   getattr(result, "firmware", None))

    @property
    def metrics(self) -> dict:
        """The scalar metrics of the run, as written to metrics.json."""
        from wipcas.sim.metrics import metrics_from
        return metrics_from(self, self.reduction)
