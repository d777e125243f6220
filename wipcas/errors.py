"""Errors the command line reports as one line with exit code 2 (never a traceback).

``UsageError`` is the base of every error caused by what the user gave: a
configuration value (:class:`wipcas.config.ConfigError`), an output location
(:class:`OutputError`) or a damaged run directory (:class:`RunDirError`).
"""
from __future__ import annotations


class UsageError(ValueError):
    """Bad user input; the message names the file/option, the value and what is allowed."""


class OutputError(UsageError):
    """The output location cannot be written (checked before a run starts)."""


class RunDirError(UsageError):
    """A run directory is missing, incomplete or inconsistent."""
