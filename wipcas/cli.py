"""Command line: a dispatcher over the subcommands in :mod:`wipcas.commands`.

``wipcas sim --config FILE --out DIR`` runs one scenario; ``wipcas claims --runs
DIR [DIR ...] --out FILE`` checks Section 6's claims; ``wipcas --help`` lists all.

One error boundary (:func:`main`): bad user input (``UsageError``, ``ConfigError``
and the ``ValueError`` of the validating constructors) becomes one line on stderr
and exit 2; SIGINT becomes one line and exit 130.  Anything else is a bug and is
not hidden.  Exit codes: :mod:`wipcas.exitcodes`.
"""
from __future__ import annotations

import argparse
import os
import importlib
import pkgutil
import sys

from . import commands, exitcodes
from .errors import IOFault
from .interrupt import guard

DESCRIPTION = """\
wipcas: closed-loop simulation of the wheeled inverted pendulum of Yue et al. (2015):
the SymPy-derived model under CasADi integration, the paper's adaptive fuzzy controllers
(as printed and corrected), Section 6's figures and claims."""


def _subcommands() -> list:
    mods = [importlib.import_module(f"{commands.__name__}.{m.name}")
            for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")]
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.NAME))


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    parser = argparse.ArgumentParser(prog="wipcas", description=DESCRIPTION,
                                     epilog=exitcodes.HELP,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"wipcas {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in _subcommands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP, epilog=exitcodes.HELP,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return parser


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def main(argv=None) -> int:
    """Run ``wipcas`` with ``argv`` (default: sys.argv[1:]); returns the exit code."""
    import matplotlib
    matplotlib.use("Agg")          # the CLI only writes files; the library never switches backends
    try:
        with guard():
            try:
                args = build_parser().parse_args(argv)
            except SystemExit as stop:   # --help, --version, usage errors (argparse printed them)
                return stop.code if isinstance(stop.code, int) else exitcodes.USAGE
            return args.func(args)
    except KeyboardInterrupt:
        print("wipcas: interrupted (SIGINT); earlier results are unchanged", file=sys.stderr)
        return exitcodes.INTERRUPTED
    except IOFault as err:               # the system failed writing an output (disk full, EIO, ...)
        print(f"wipcas: error: {_one_line(err)}", file=sys.stderr)
        return exitcodes.IO_ERROR
    except ValueError as err:            # UsageError, ConfigError, validating constructors
        print(f"wipcas: error: {_one_line(err)}", file=sys.stderr)
        return exitcodes.USAGE
    except BrokenPipeError:              # `wipcas scenarios | head`: the reader left, not an error
        # Python would report the pipe again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
