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


@contextmanager
def held_c_stderr():
    """Hold what C code (CasADi, SUNDIALS) writes to file descriptor 2 while active, and
    pass it on at the end -- unless a SIGINT arrived: then it is only their complaint
    about the interrupted right-hand side ("rhs failed: KeyboardInterrupt") and is
    dropped, so that an interrupt prints exactly one line."""
    import os
    import sys
    import tempfile
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except OSError:
        yield
        return
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if not interrupted():
                held.seek(0)
                data = held.read()
                while data:
                    data = data[os.write(2, data):]
