"""``wipcas scenarios [--copy NAME --out FILE]``: list the shipped scenarios, or copy one out."""
from __future__ import annotations

NAME = "scenarios"
HELP = "list the scenario files shipped with wipcas, or copy one out to edit"
ORDER = 90


def add_arguments(p) -> None:
    """The options of ``wipcas scenarios``: ``--copy NAME`` and ``--out FILE``."""
    p.add_argument("--copy", metavar="NAME", help="shipped scenario to copy (e.g. paper)")
    p.add_argument("--out", help="file to write the copy to (with --copy; new, or a file an "
                                 "earlier wipcas wrote)")


def run(args) -> int:
    """List the shipped scenarios, or copy one (``--copy NAME --out FILE``). Returns 0."""
    from wipcas.io import shipped as scenario_files
    from wipcas.base.errors import UsageError
    from wipcas.io.rundir import write_text_atomic

    if args.copy is None:
        if args.out is not None:
            raise UsageError("--out needs --copy NAME")
        for name in scenario_files.names():
            print(name)
        return 0
    src = scenario_files.shipped(args.copy)
    if src is None:
        raise UsageError(f"--copy = {args.copy!r}: not a shipped scenario; "
                         f"one of {scenario_files.names()}")
    if args.out is None:
        raise UsageError("--copy needs --out FILE")
    print(write_text_atomic(args.out, src.read_text(encoding="utf-8"), "toml",
                            f"scenarios --copy {args.copy}"))
    return 0
