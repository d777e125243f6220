"""Subcommands of ``wipcas``: one module each, discovered by :mod:`wipcas.cli.app`.

A subcommand module defines

    NAME: str                      the subcommand (``wipcas NAME ...``)
    HELP: str                      one line for ``wipcas --help``
    ORDER: int                     position in ``--help`` (optional; default 100)
    add_arguments(parser) -> None  its options
    run(args) -> int               its work; returns an exit code of wipcas.cli.exitcodes

``run`` raises :class:`wipcas.base.errors.UsageError` (or ``ConfigError``) for bad
input; the top-level boundary in :func:`wipcas.cli.app.main` turns it into one line
and exit 2, and a SIGINT into one line and exit 130.  Adding a subcommand is
adding a module here -- nothing else to edit.
"""
