"""Options shared by the study commands (``wipcas mc``, ``wipcas roa``): where the runs go."""
from __future__ import annotations


def add_backend_arguments(p) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of CPUs)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster instead, e.g. tcp://HOST:8786 (README)")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
