"""``rk43``: the classical RK4 made adaptive by an embedded 3rd-order estimate, in C, one call
per run -- the compiled driver of ``dopri5`` (:mod:`.dopri5`) with the pair
:data:`~wipcas.sim.integrators.tableaus.RK43` instead of Dormand-Prince 5(4).

Everything but the pair is dopri5's: SciPy's error norm, step-size controller (exponent
-1/4 for the 3rd-order estimate) and initial step; every step landing on each breakpoint
(noise sample, push); the rows by dense output (here the cubic Hermite interpolant of the
step's ends); a fall located on it; the batch of whole runs on threads, equal to its single
runs bit for bit; the VM twin without a compiler.

Where it pays: five right-hand-side evaluations a step against dopri5's seven when no step
can carry the FSAL stage on (each step ends on a breakpoint: sensor noise held at 100 Hz),
so every step is 10 ms at most and dopri5's 5th order is far below the tolerance
(docs/integrators.md: ``robust.toml``'s runs, both pairs against cvodes).  Where the steps
are free to grow (no noise), dopri5 takes fewer.
"""
from __future__ import annotations

from dataclasses import dataclass

from wipcas.sim.closedloop import ClosedLoop
from wipcas.sim.integrators import dopri5
from wipcas.sim.integrators.common import RawRun
from wipcas.sim.integrators.tableaus import RK43

NAME = "rk43"
#: ``run(..., outputs=False)`` gives the metrics' reduction without grid columns
SUMMARIES = True


@dataclass(frozen=True)
class Options(dopri5.Options):
    """Options of ``rk43`` (validated at construction): dopri5's, for this pair."""

    NAME = "rk43"


def build_engine(cl: ClosedLoop, **how) -> dopri5.Engine | None:
    """:func:`dopri5.build_engine` for the pair RK43 (``how``: its options)."""
    return dopri5.build_engine(cl, tableau=RK43, **how)


def engine(cl: ClosedLoop) -> dopri5.Engine | None:
    """The compiled rk43 engine of the loop ``cl`` (built once and kept by ``cl``), or None
    without a C compiler."""
    return dopri5.engine(cl, RK43)


def prepare(cl: ClosedLoop, vm: bool) -> None:
    """Build (or load) the compiled engine before the runs, unless ``vm``."""
    dopri5.prepare(cl, vm, RK43)


def run(cl: ClosedLoop, scs: list, vm: bool, workers: int, outputs: bool = True) -> list[RawRun]:
    """Runs of one structure (:func:`dopri5.run` with the pair RK43)."""
    return dopri5.run(cl, scs, vm, workers, outputs, RK43)


def run_vm(cl: ClosedLoop, sc) -> RawRun:
    """The VM twin (:func:`dopri5.run_vm` with the pair RK43)."""
    return dopri5.run_vm(cl, sc, RK43)
