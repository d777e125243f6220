"""What every integrator driver shares: the build lock, the wall-clock budget, the held
noise stream, the grid event scan and :class:`RawRun`, what a driver returns (the result
is assembled from it by :mod:`wipcas.sim.integration`).

Budget: ``sim.max_wall_s`` bounds the integration only.  The compilation happens before the
clock starts (it has its own timeout, ``$WIPCAS_CC_TIMEOUT``, see ``wipcas.sim.compiler``), and
the time spent building integrators or mapped functions (or waiting for another thread's
build) is not counted, so a run's outcome does not depend on a cold or warm cache.

Noise: a ``numpy.random.default_rng(noise.seed)`` stream of samples at ``noise.rate_hz``,
held between samples, added to the controller's measurement only.
"""
from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim.outcome import Ending, Stop


@dataclass
class RawRun:
    """A driver's run on the output grid: ``t`` (n_out + 1), ``X`` (rows x 7) and ``D``
    (rows x n_diag; rows after ``ending.k`` are never read), how it ended, and optionally
    the fall time located by the driver (else it is interpolated on the grid), a
    precomputed metrics summary and the driver's statistics."""

    t: np.ndarray
    X: np.ndarray
    D: np.ndarray
    diag_names: list
    ending: Ending
    t_start: float
    t_fall: float | None = None
    stats: dict = field(default_factory=dict)
    reduction: object = None
    """The metrics' :class:`~wipcas.sim.metrics.Reduction` of the kept rows, if the driver
    made it (dopri5's C pass); then ``X`` and ``D`` may be None (a batch without columns)."""
    owned: bool = False
    """True if ``t``, ``X`` and ``D`` belong to this run alone (no buffer the driver reuses):
    the result's columns are then views of them instead of copies (dopri5)."""


def kept_rows(ending: Ending) -> int:
    """How many grid rows (0, 1, ...) a run that ended with ``ending`` keeps: through the
    fall row, the last row written (completed, failed, budget), or the rows before the
    divergence."""
    return ending.k if ending.stop is Stop.DIVERGED else ending.k + 1


#: held while CasADi Functions are built (closed loops, compiled libraries, integrators, maps)
build_lock = threading.RLock()


class Budget:
    """The wall-clock time a run spends integrating: building Functions is excluded."""

    def __init__(self, limit: float):
        self.limit = limit
        self.t0 = time.perf_counter()
        self.excluded = 0.0

    @contextmanager
    def building(self):
        """Build Functions under the build lock; the time (and any wait) is not counted."""
        t = time.perf_counter()
        try:
            with build_lock:
                yield
        finally:
            self.excluded += time.perf_counter() - t

    def exceeded(self) -> bool:
        """True once the wall time since the start, less the excluded time (compilation,
        set-up), is over the limit ``[sim] max_wall_s``."""
        return time.perf_counter() - self.t0 - self.excluded > self.limit



# --------------------------------------------------------------------------- inputs
def noise_samples(scenario, n_samples: int) -> np.ndarray | None:
    """(n_samples, 7) held sensor-noise samples (None without noise): sample s holds on
    [s / rate_hz, (s + 1) / rate_hz)."""
    nz = scenario.noise
    if not nz.active:
        return None
    samples = np.random.default_rng(nz.seed).standard_normal((n_samples, 7))
    with np.errstate(over="ignore"):       # an absurd std gives inf: the run then diverges
        samples *= np.asarray(nz.std)      # (in place: the same products, no second array)
    return samples



def first_event(t, X):
    """(Stop, k) of the first fall or bad state on the grid rows, or None."""
    absX = np.abs(X)
    bad = ~(absX.max(axis=1) <= DIVERGENCE_LIMIT)          # also NaN
    fall = absX[:, 3] >= FALL_ANGLE
    kb = int(np.argmax(bad)) if bad.any() else None
    kf = int(np.argmax(fall)) if fall.any() else None
    if kf is not None and (kb is None or kf <= kb):
        return Stop.FELL, kf
    if kb is not None:
        return Stop.DIVERGED, kb
    return None


