"""Exit codes of the ``wipcas`` command line (documented in ``wipcas --help`` and the docs,
*Command line, exit codes and run directories*)::

    0    the run completed (settled or not)
    2    usage or configuration error (one-line message, no traceback)
    3    the vehicle fell
    4    it diverged, the integrator failed, or a budget was exceeded
    5    wipcas tune: the verification run completed but did not settle (nothing written)
    6    the firmware in the loop stopped the controller (``implementation = "firmware"``:
         wip_init refused the configuration, or wip_step returned a stopping status)
    69   a study lost its workers or its scheduler (no progress within --dask-timeout, or a
         local worker killed twice): the runs finished so far are kept as a *partial* study
    70   internal error (a bug in wipcas): one line and a hint to report it
    74   an operating-system error writing an output or the compile cache (disk full, file
         too large, I/O error, name too long): one line naming the path and the error
    129  hung up (SIGHUP)
    130  interrupted (SIGINT)
    143  terminated (SIGTERM)

129/130/143 follow the shell's 128 + signal number convention; 69, 70 and 74 are
sysexits.h's EX_UNAVAILABLE, EX_SOFTWARE and EX_IOERR.
"""
from __future__ import annotations

OK = 0
USAGE = 2
FELL = 3
DIVERGED = 4
NOT_SETTLED = 5
FIRMWARE_FAULT = 6
UNAVAILABLE = 69
INTERNAL = 70
IO_ERROR = 74
HANGUP = 129
INTERRUPTED = 130
TERMINATED = 143

#: Outcome (wipcas.sim.outcome, a str enum) -> exit code (docs/core.md).  Keyed by the values,
#: so that this module imports nothing: the CLI sets its signal handlers after importing it.
OUTCOME_EXIT = {"settled": OK, "completed": OK, "fell": FELL, "diverged": DIVERGED,
                "firmware_fault": FIRMWARE_FAULT}

HELP = """exit status:
  0    the run completed (settled or not)
  2    usage or configuration error
  3    the vehicle fell
  4    it diverged, the integrator failed, or a budget was exceeded
  5    wipcas tune: the verification run did not settle (nothing written)
  6    the firmware in the loop stopped the controller (implementation = "firmware")
  69   a study lost its workers or scheduler (partial results kept, marked partial)
  70   internal error (a bug in wipcas; please report it)
  74   operating-system error writing an output or the cache (disk full, I/O error, ...)
  129  hung up (SIGHUP)
  130  interrupted (SIGINT)
  143  terminated (SIGTERM)"""


def for_outcome(outcome: str) -> int:
    """Exit code of a run's ``metrics["outcome"]``."""
    try:
        return OUTCOME_EXIT[str(getattr(outcome, "value", outcome))]
    except KeyError:
        raise ValueError(f"outcome = {outcome!r}: must be one of {list(OUTCOME_EXIT)}") from None
