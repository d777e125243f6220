"""How a run ended, and its verdict (docs/core.md, "Outcome").

Two enums, one meaning each:

* :class:`Stop` -- why the integration stopped (what a driver reports):
  ``completed`` (reached t_end), ``fell`` (|theta| reached pi/2), ``diverged`` (a state
  not finite or above the divergence limit), ``failed`` (the integrator gave up),
  ``budget`` (``[sim] max_wall_s`` exceeded), ``firmware_fault`` (the firmware in the loop
  returned a status that stops the controller, or ``wip_init`` refused; issue 17).
* :class:`Outcome` -- the verdict of the run (``metrics["outcome"]``, runs.csv, exit codes):
  ``settled``, ``completed``, ``fell``, ``diverged``, ``firmware_fault``.  An integrator
  failure and an exceeded budget are ``diverged`` (their message says which).  A firmware
  status that only rejects one sample (zero torque for it) is recorded, not an outcome: the
  physics then decides (``WIP_ERR_FALLEN`` is a fall, not a fault).

A driver returns an :class:`Ending` (stop, grid index, message); :func:`verdict` is the one
place that turns an ending (plus the settle test and the first non-finite recorded value)
into an Outcome.  The exit codes are a table over Outcome in :mod:`wipcas.cli.exitcodes`.
"""
from __future__ import annotations

from dataclasses import dataclass

from wipcas.base.options import Option


class Stop(Option):
    """Why an integration stopped."""

    COMPLETED = "completed"
    FELL = "fell"
    DIVERGED = "diverged"
    FAILED = "failed"
    BUDGET = "budget"
    FIRMWARE_FAULT = "firmware_fault"


class Outcome(Option):
    """The verdict of a run (``metrics["outcome"]``)."""

    SETTLED = "settled"
    COMPLETED = "completed"
    FELL = "fell"
    DIVERGED = "diverged"
    FIRMWARE_FAULT = "firmware_fault"


#: the verdict names in a fixed order (tables, figures, counts)
OUTCOMES = tuple(o.value for o in Outcome)


@dataclass(frozen=True)
class Ending:
    """How a driver's run ended: ``stop`` at output-grid row ``k`` (for ``completed``: the
    number of intervals run); ``message`` for a failure (the integrator's words)."""

    stop: Stop
    k: int
    message: str | None = None


def verdict(stop: Stop, settled: bool, nonfinite_first: bool) -> Outcome:
    """The Outcome of a run that stopped with ``stop``; ``settled``: the settle criterion
    holds; ``nonfinite_first``: a recorded value became NaN/inf before any fall."""
    if stop is Stop.FELL and not nonfinite_first:
        return Outcome.FELL
    if stop in (Stop.DIVERGED, Stop.FAILED, Stop.BUDGET) or nonfinite_first:
        return Outcome.DIVERGED
    if stop is Stop.FIRMWARE_FAULT:
        return Outcome.FIRMWARE_FAULT
    return Outcome.SETTLED if settled else Outcome.COMPLETED
