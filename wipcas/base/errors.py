"""Errors the command line reports as one line (never a traceback): exit 2, or 74 for
:class:`IOFault`.

``UsageError`` is the base of every error caused by what the user gave: a
configuration value (:class:`wipcas.io.config.ConfigError`), an output location
(:class:`OutputError`) or a damaged run directory (:class:`RunDirError`).
"""
from __future__ import annotations


class UsageError(ValueError):
    """Bad user input; the message names the file/option, the value and what is allowed."""


class ConfigError(UsageError):
    """Invalid scenario file: the message names the file, the key, the value and what is
    allowed.  Raised by :mod:`wipcas.io.config` (and re-exported there as
    ``wipcas.io.config.ConfigError``); a :class:`UsageError`, hence also a ``ValueError``."""


class OutputError(UsageError):
    """The output location cannot be written (checked before a run starts)."""


class RunDirError(UsageError):
    """A run directory is missing, incomplete or inconsistent."""


class IOFault(Exception):
    """An operating-system error while writing an output (disk full, file too large, an
    I/O error, a name too long): exit 74 (:data:`wipcas.cli.exitcodes.IO_ERROR`).  Not a
    UsageError: the input was fine, the system failed.  The message names the path and
    the error; the staging files are removed and an earlier result is unchanged."""
