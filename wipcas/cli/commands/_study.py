"""Options shared by the study commands (``wipcas mc``, ``wipcas roa``): where the runs go."""
from __future__ import annotations

import math

#: --dask-timeout's default, seconds without progress before a Dask study gives up.
DASK_TIMEOUT_S = 120.0


def _seconds(text: str) -> float:
    import argparse
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"--dask-timeout = {text!r}: must be a number of seconds > 0")
    return v


def add_backend_arguments(p) -> None:
    """--workers, --scheduler, --dask-timeout and --quiet."""
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of CPUs)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster instead, e.g. tcp://HOST:8786 (README)")
    p.add_argument("--dask-timeout", type=_seconds, default=DASK_TIMEOUT_S, metavar="S",
                   help=f"with --scheduler: stop when no chunk finished for S seconds (all "
                        f"workers gone), keeping a partial study, exit 69 (default {DASK_TIMEOUT_S:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
