"""``wipcas roa``: the region of attraction over a grid of initial (theta, theta_dot).

Grid point (i, j) is run ``i * N_theta_dot + j`` with theta(0) = theta[i] and
theta_dot(0) = theta_dot[j]; everything else is the scenario as written (its
``[controller] torque_limit`` and ``[noise]`` included; ``[montecarlo]`` is not used).
It runs on the same batch engine and backends as ``wipcas mc``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from wipcas.base.errors import UsageError
from wipcas.studies.batch import Batch
from wipcas.studies.montecarlo import timed_points
from wipcas.studies.sampling import RunPoint
from wipcas.sim.scenario import Scenario

COLUMNS = ("run", "theta", "theta_dot")
#: At most this many points per axis (so a grid has at most 10^6 runs; issue 10).
MAX_GRID = 1000


def parse_grid(flag: str, text: str, limit: float | None = None) -> np.ndarray:
    """``LO:HI:N`` -> N evenly spaced values from LO to HI (N >= 1; N = 1 needs LO = HI).
    UsageError (a ValueError) naming the flag, the value and the rule."""
    parts = str(text).split(":")
    rule = "must be LO:HI:N with numbers LO <= HI and an integer N >= 1 (e.g. -0.5:0.5:21)"
    if len(parts) != 3:
        raise UsageError(f"{flag} = {text!r}: {rule}")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise UsageError(f"{flag} = {text!r}: {rule}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or n < 1 or (n == 1 and lo != hi):
        raise UsageError(f"{flag} = {text!r}: {rule}")
    if n > MAX_GRID:
        raise UsageError(f"{flag} = {text!r}: N = {n} points; at most {MAX_GRID} per axis")
    if limit is not None and max(abs(lo), abs(hi)) >= limit:
        raise UsageError(f"{flag} = {text!r}: |value| must stay below {limit:.6g} (upright)")
    return np.linspace(lo, hi, n)


def grid_points(theta: np.ndarray, theta_dot: np.ndarray) -> list[RunPoint]:
    """The run points of the grid: point (i, j) = (theta[i], theta_dot[j]) is run
    i * len(theta_dot) + j."""
    return [RunPoint(i * len(theta_dot) + j, (("theta", float(th)), ("theta_dot", float(td))))
            for i, th in enumerate(theta) for j, td in enumerate(theta_dot)]


def run_roa(scenario: Scenario, theta: np.ndarray, theta_dot: np.ndarray, backend,
            quiet: bool = True) -> tuple[list[dict], float]:
    """(rows, wall_time_s) over the grid, in run order (PartialStudy if the backend
    loses its workers)."""
    t0 = time.perf_counter()
    return timed_points(Batch(scenario), grid_points(theta, theta_dot), backend, quiet,
                        "wipcas roa", t0)
