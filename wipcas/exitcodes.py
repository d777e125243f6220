"""Exit codes of the ``wipcas`` command line (documented in ``wipcas --help`` and the README).

    0    the run completed (settled or not)
    2    usage or configuration error (one-line message, no traceback)
    3    the vehicle fell
    4    it diverged, the integrator failed, or a budget was exceeded
    5    wipcas tune: the verification run completed but did not settle (nothing written)
    130  interrupted (SIGINT)
"""
from __future__ import annotations

OK = 0
USAGE = 2
FELL = 3
DIVERGED = 4
NOT_SETTLED = 5
INTERRUPTED = 130

#: metrics["outcome"] -> exit code (docs/core.md).
OUTCOME_EXIT = {"settled": OK, "completed": OK, "fell": FELL, "diverged": DIVERGED}

HELP = """exit status:
  0    the run completed (settled or not)
  2    usage or configuration error
  3    the vehicle fell
  4    it diverged, the integrator failed, or a budget was exceeded
  5    wipcas tune: the verification run did not settle (nothing written)
  130  interrupted (SIGINT)"""


def for_outcome(outcome: str) -> int:
    """Exit code of a run's ``metrics["outcome"]``."""
    try:
        return OUTCOME_EXIT[outcome]
    except KeyError:
        raise ValueError(f"outcome = {outcome!r}: must be one of {list(OUTCOME_EXIT)}") from None
