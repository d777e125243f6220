"""SIGINT handling that survives CasADi.

A SIGINT that arrives while CasADi evaluates a right-hand side is turned by
CasADi into a failed RHS call (cvodes: ``CV_RHSFUNC_FAIL``), which a caller
would otherwise record as an integrator failure.  Inside :func:`guard` the
handler also sets a flag, so code that catches the integrator's RuntimeError
can call :func:`raise_if_interrupted` and turn it back into KeyboardInterrupt:
an interrupted integration is never recorded as a result.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

_flag = threading.Event()
_depth = 0


def interrupted() -> bool:
    """True once a SIGINT arrived inside the outermost active :func:`guard`."""
    return _flag.is_set()


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a SIGINT arrived (call after a CasADi call returns or fails)."""
    if _flag.is_set():
        raise KeyboardInterrupt


def _handler(signum, frame):
    _flag.set()
    raise KeyboardInterrupt


@contextmanager
def guard():
    """Record SIGINTs in a flag (and raise KeyboardInterrupt as usual) while active.
    Re-entrant; a no-op outside the main thread (signals go to the main thread only)."""
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0:
        _flag.clear()
        previous = signal.signal(signal.SIGINT, _handler)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            signal.signal(signal.SIGINT, previous)
