"""SIGINT, SIGTERM and SIGHUP handling that survives CasADi.

A signal that arrives while CasADi evaluates a right-hand side is turned by
CasADi into a failed RHS call (cvodes: ``CV_RHSFUNC_FAIL``), which a caller
would otherwise record as an integrator failure.  Inside :func:`guard` the
handler also sets a flag, so code that catches the integrator's RuntimeError
can call :func:`raise_if_interrupted` and turn it back into :class:`Interrupted`
(a KeyboardInterrupt that carries the signal number): an interrupted integration
is never recorded as a result.  SIGTERM and SIGHUP are handled exactly like
SIGINT; :func:`install` (the command line's first act) sets the handlers for the
whole process, so that a signal while the program is still loading is one line too.
Inside :func:`deferred` a signal waits for the block's end (an import that must not be cut
in half), and then raises.  A signal that lands in importlib's module-lock callback (a
weakref callback: an exception there is printed as "Exception ignored" and dropped) is sent
again a moment later, after the callback has returned.
"""
from __future__ import annotations

import _signal
import os
import signal
import threading
import time
from contextlib import contextmanager

#: The signals that stop wipcas cleanly (those this platform has).
SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
_SIGNALS_RAW = tuple(int(s) for s in SIGNALS)
_SIGINT_RAW = int(signal.SIGINT)

_flag = threading.Event()
_depth = 0
_signum = signal.SIGINT
_defer = 0          # active deferred() blocks
_arrived = 0        # stopping signals handled in this process so far


class Interrupted(KeyboardInterrupt):
    """A stopping signal arrived: ``signum`` is which one (SIGINT, SIGTERM or SIGHUP).
    A KeyboardInterrupt, so that every ``except KeyboardInterrupt`` path treats all three alike."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        """``"SIGINT"``, ``"SIGTERM"``, ``"SIGHUP"``."""
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130, 143, 129): the shell's convention."""
        return 128 + self.signum


def interrupted() -> bool:
    """True once a stopping signal arrived inside the outermost active :func:`guard`."""
    return _flag.is_set()


def pending() -> Interrupted | None:
    """The :class:`Interrupted` of the signal that arrived (None if none did): for an
    exception that a signal caused but that is not one (an import in C code turns
    KeyboardInterrupt into ImportError, CasADi into RuntimeError)."""
    return Interrupted(_signum) if _flag.is_set() else None


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` if a stopping signal arrived (call after a CasADi call
    returns or fails)."""
    if _flag.is_set():
        raise Interrupted(_signum)


#: the process whose handlers these are (set where they are installed): a child forked with
#: them (a pool worker before its initializer resets them) takes the default action instead
_owner = os.getpid()


def _handler(signum, frame):
    global _signum, _arrived
    if os.getpid() != _owner:
        # a forked child: no Interrupted there (it would print a traceback from the
        # worker's bootstrap); the signal's default action, as if it had no handler
        _signal.signal(signum, _signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    _signum = signum
    _arrived += 1
    _flag.set()
    if _defer:
        return          # inside deferred(): raised when its block ends
    if _in_lock_callback(frame):
        # importlib's module-lock callback runs as a weakref callback, where an exception
        # is printed as "Exception ignored in ..." and dropped: a thread sends the signal
        # again a moment later, to be handled once the callback (a few bytecodes) has
        # returned (os.kill from here would run this handler at once, inside the callback)
        threading.Thread(target=_send_again, args=(signum,), daemon=True).start()
        return
    raise Interrupted(signum)


#: how long the thread waits before it sends a signal again (the callback returns in us)
RESEND_DELAY_S = 0.005


def _send_again(signum: int) -> None:
    time.sleep(RESEND_DELAY_S)
    os.kill(os.getpid(), signum)


def _in_lock_callback(frame) -> bool:
    """True in importlib's ``_get_module_lock.<locals>.cb`` (a weakref callback), or in
    code it called (this handler, when a signal comes back before it has returned)."""
    for _ in range(32):
        code = getattr(frame, "f_code", None)
        if code is None:
            return False
        if code.co_name == "cb" and code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def install() -> dict:
    """Handle SIGINT, SIGTERM and SIGHUP by raising :class:`Interrupted` (the command line
    does this first, and undoes it with :func:`restore` when it returns; the library never
    does).  A SIGTERM or SIGHUP that the process inherited as ignored (``nohup``) stays
    ignored, as in :func:`guard`.  Returns the previous handlers."""
    global _owner
    previous = {}
    if threading.current_thread() is not threading.main_thread():
        return previous
    _owner = os.getpid()
    for sig in SIGNALS:
        if sig == signal.SIGINT or signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, _handler)
    return previous


def restore(previous: dict) -> None:
    """Put back the handlers that :func:`install` returned."""
    for sig, old in previous.items():
        signal.signal(sig, old if old is not None else signal.SIG_DFL)


def _set_handlers(keep_ours: bool = False) -> dict:
    """Set :func:`_handler` for SIGINT, and for SIGTERM and SIGHUP unless ignored; the raw
    previous handlers (``keep_ours``: where it is set already, nothing is changed).  The
    C-level functions of the signal module: signal.signal wraps every handler in an enum,
    a third of a single dopri5 run's Python time; the raw handlers go back unchanged."""
    previous = {}
    for sig in _SIGNALS_RAW:
        current = _signal.getsignal(sig)
        if keep_ours and current is _handler:
            continue
        if sig == _SIGINT_RAW or current != _signal.SIG_IGN:
            previous[sig] = _signal.signal(sig, _handler)
    return previous


def _put_back(previous: dict) -> None:
    """Restore the raw handlers that :func:`_set_handlers` returned."""
    for sig, old in previous.items():
        _signal.signal(sig, old if old is not None else _signal.SIG_DFL)


@contextmanager
def guard():
    """Record SIGINT, SIGTERM and SIGHUP in a flag (and raise :class:`Interrupted`) while
    active; any other exception that leaves it after such a signal becomes that
    :class:`Interrupted` (chained).  Re-entrant; a no-op outside the main thread (signals go
    to the main thread only).  A SIGTERM or SIGHUP that is ignored when the outermost guard
    starts stays ignored."""
    global _depth, _owner
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0:
        _flag.clear()
        _owner = os.getpid()
        previous = _set_handlers()
    _depth += 1
    try:
        yield
    except Exception as err:
        # C code that the signal interrupted may hand back another exception instead (a SWIG
        # wrapper: "SystemError: ... returned a result with an exception set"): while the
        # flag is set, that is the signal, not a result or a failure
        if _flag.is_set():
            raise Interrupted(_signum) from err
        raise
    finally:
        _depth -= 1
        if _depth == 0:
            _put_back(previous)


@contextmanager
def deferred():
    """A stopping signal that arrives inside the block is recorded (the flag of
    :func:`interrupted`) but not raised there: the block runs to its end, and then
    :class:`Interrupted` is raised.  For work that a signal must not cut in half, such as an
    import done while the workers compute: a KeyboardInterrupt raised inside importlib is
    printed as "Exception ignored in ..." and can leave an extension module half initialised
    (the interpreter then aborted at exit: "Fatal Python error: PyThreadState_Get").
    Re-entrant; a no-op outside the main thread.  Installs wipcas's handlers for the block
    if they are not installed (then restores the previous ones), as :func:`guard` does."""
    global _defer, _owner
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    if _defer == 0:
        previous = _set_handlers(keep_ours=True)
        if previous:
            _owner = os.getpid()
    before = _arrived
    outermost = _defer == 0
    _defer += 1
    try:
        yield
    except Exception as err:
        if outermost and _arrived != before:
            raise Interrupted(_signum) from err
        raise
    finally:
        _defer -= 1
        if outermost:
            _put_back(previous)
    if outermost and _arrived != before:
        raise Interrupted(_signum)


@contextmanager
def held_c_stderr():
    """Hold what C code (CasADi, SUNDIALS) writes to file descriptor 2 while active, and
    pass it on at the end -- unless a stopping signal arrived: then it is only their complaint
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
