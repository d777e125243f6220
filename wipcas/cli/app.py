"""Command line: a dispatcher over the subcommands in :mod:`wipcas.cli.commands`.

``wipcas sim --config FILE --out DIR`` runs one scenario; ``wipcas claims --runs
DIR [DIR ...] --out FILE`` checks Section 6's claims; ``wipcas --help`` lists all.

One error boundary (:func:`main`): bad user input, and only that, is a
:class:`~wipcas.base.errors.UsageError` (``ConfigError``, ``OutputError``,
``RunDirError``, ``BackendError`` are subclasses): one line on stderr and exit 2.  The
validating constructors raise plain ``ValueError``; user input reaches them through
:mod:`wipcas.io.config` and the commands, which re-raise it as ``ConfigError`` /
``UsageError`` naming the file, key or flag.  SIGINT, SIGTERM and SIGHUP become one line
and exit 130, 143 and 129 (also while the program is still loading: the handlers are set
before anything heavy is imported, so this module imports only what that needs).  Any
other exception (a plain ``ValueError`` from deep inside, ``TypeError``, ``KeyError``,
...) is a bug in wipcas: one line ``wipcas: internal error: <Type>: <message> (this is a
bug in wipcas; please report it with the command line)`` and exit 70
(:data:`~wipcas.cli.exitcodes.INTERNAL`); the traceback is printed too when the
environment variable ``WIPCAS_DEBUG`` is ``1``.  Exit codes: :mod:`wipcas.cli.exitcodes`.

Controller plug-ins (docs/controllers.md): after the arguments are parsed and before the
command runs, the modules named in ``WIPCAS_PLUGINS`` (comma-separated) and those of the
entry-point group ``wipcas.controllers`` are imported; one that fails to import is one
line naming it and exit 2.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import warnings

from wipcas.cli import exitcodes
from wipcas.base.errors import IOFault, UsageError
from wipcas.base.interrupt import guard, install, pending, restore

DESCRIPTION = """\
wipcas: closed-loop simulation of the wheeled inverted pendulum of Yue et al. (2015):
the SymPy-derived model under CasADi integration, the paper's adaptive fuzzy controllers
(as printed and corrected), Section 6's figures and claims."""


def _subcommands() -> list:
    import importlib
    import pkgutil

    from wipcas.cli import commands
    mods = [importlib.import_module(f"{commands.__name__}.{m.name}")
            for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")]
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.NAME))


def build_parser():
    """The ``wipcas`` argument parser (an ``argparse.ArgumentParser``), one subparser per command."""
    import argparse

    from wipcas.base.version import version
    __version__ = version()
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


#: BLAS thread pools the command line keeps to one thread unless the user set them: wipcas's
#: linear algebra is small (at most 107 x 107), and a pool's threads spin after each call,
#: taking CPU from a study's own workers, which use every core (3 % of a `wipcas mc` process's
#: samples were OpenBLAS's spinning thread; Dask's nanny sets the same for its workers)
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def main(argv=None) -> int:
    """Run ``wipcas`` with ``argv`` (default: sys.argv[1:]); returns the exit code."""
    if argv is None and "numpy" not in sys.modules:    # the command line, before numpy loads
        for name in BLAS_THREADS:
            os.environ.setdefault(name, "1")
    previous = install()           # first: a signal while loading is one line too
    code = None
    try:
        try:
            with warnings.catch_warnings():    # restores showwarning for in-process callers
                warnings.showwarning = _one_line_warning
                code = _main(argv)
        except Exception:
            if pending() is None:
                raise
            code = _stopped(pending())   # e.g. numpy's C import turned the signal into ImportError
        return code
    finally:
        if argv is None and code is not None:
            # the command line (sys.argv): the work is done and its results written; a
            # signal while the interpreter shuts down must not turn that into a kill
            restore({sig: signal.SIG_IGN for sig in previous})
            # and every object it made lives until the exit: frozen, the interpreter's
            # shutdown does not collect them one more time (0.2-0.4 s of a study's process,
            # docs/batch-speed.md); outputs are closed before this point, never by a collector
            gc.freeze()
        else:
            restore(previous)


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """A warning on the command line: one line on stderr, without the source location
    (it is about the user's input, not wipcas's code)."""
    print(f"wipcas: warning: {message}", file=sys.stderr if file is None else file)


_STOPPED = {"SIGINT": "interrupted", "SIGTERM": "terminated", "SIGHUP": "hung up"}


def _stopped(err: KeyboardInterrupt) -> int:
    """One line for a stopping signal (a plain KeyboardInterrupt is a SIGINT); its exit code."""
    name = getattr(err, "name", "SIGINT")
    code = getattr(err, "exit_code", exitcodes.INTERRUPTED)
    try:
        print(f"wipcas: {_STOPPED.get(name, 'stopped')} ({name}); earlier results are unchanged",
              file=sys.stderr)
    except (OSError, ValueError):    # SIGHUP: the terminal may be gone
        pass
    return code


def _workers_lost():
    """backends.WorkersLost, imported only when an exception reaches that clause (the
    study commands write their partial study themselves; this is the boundary's net)."""
    from wipcas.studies.backends import WorkersLost
    return WorkersLost


def _load_plugins() -> None:
    """Import the controller plug-ins (``WIPCAS_PLUGINS``, entry points ``wipcas.controllers``)
    before the command runs; a module that fails is a PluginError (one line, exit 2)."""
    from importlib.metadata import entry_points
    if os.environ.get("WIPCAS_PLUGINS", "").strip() or entry_points(group="wipcas.controllers"):
        from wipcas.control.registry import load_plugins
        load_plugins()


def _agg_backend() -> None:
    """The CLI only writes files: matplotlib's Agg backend (the library never switches
    backends).  Without importing matplotlib (about 1 s) unless it is imported already:
    ``MPLBACKEND`` is read when it is first imported, by a figure-writing command only."""
    if "matplotlib" in sys.modules:
        sys.modules["matplotlib"].use("Agg")
    else:
        os.environ["MPLBACKEND"] = "Agg"


def _main(argv) -> int:
    try:
        with guard():
            _agg_backend()
            try:
                args = build_parser().parse_args(argv)
            except SystemExit as stop:   # --help, --version, usage errors (argparse printed them)
                return stop.code if isinstance(stop.code, int) else exitcodes.USAGE
            _load_plugins()
            return args.func(args)
    except KeyboardInterrupt as err:     # interrupt.Interrupted: SIGINT, SIGTERM, SIGHUP
        return _stopped(err)
    except IOFault as err:               # the system failed writing an output (disk full, EIO, ...)
        print(f"wipcas: error: {_one_line(err)}", file=sys.stderr)
        return exitcodes.IO_ERROR
    except UsageError as err:            # ConfigError, OutputError, RunDirError, BackendError
        if pending() is not None:        # a signal that C code turned into an exception
            return _stopped(pending())
        print(f"wipcas: error: {_one_line(err)}", file=sys.stderr)
        return exitcodes.USAGE
    except _workers_lost() as err:       # a study's backend lost its workers or scheduler
        print(f"wipcas: error: the study lost its workers: {_one_line(err)}", file=sys.stderr)
        return exitcodes.UNAVAILABLE
    except BrokenPipeError:              # `wipcas scenarios | head`: the reader left, not an error
        # Python would report the pipe again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as err:             # anything else is a bug in wipcas, never a "usage error"
        if pending() is not None:        # a signal that C code turned into an exception
            return _stopped(pending())
        return _internal(err)


#: the environment variable that adds the traceback to an internal error's line
DEBUG_ENV = "WIPCAS_DEBUG"


def internal_error_line(err: BaseException) -> str:
    """The one line printed for an internal error (exit 70)."""
    return (f"wipcas: internal error: {type(err).__name__}: {_one_line(err)} "
            "(this is a bug in wipcas; please report it with the command line)")


def _internal(err: BaseException) -> int:
    """Report an exception that is not the user's fault: one line (and the traceback if
    WIPCAS_DEBUG=1); exit 70."""
    try:
        if os.environ.get(DEBUG_ENV) == "1":
            import traceback
            traceback.print_exception(type(err), err, err.__traceback__, file=sys.stderr)
        print(internal_error_line(err), file=sys.stderr)
    except (OSError, ValueError):        # stderr closed: the exit code still says it
        pass
    return exitcodes.INTERNAL


if __name__ == "__main__":
    sys.exit(main())
