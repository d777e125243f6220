"""One validation module for every layer: real numbers, finite / positive / non-negative /
range checks, integers, the upright tilt and noise standard deviations.

Every failure is one line in one format::

    <where> = <value, shortened>: <what is allowed>[ (<why this value is not>)]

e.g. ``sim.t_end = -1.0: must be a finite number > 0`` or ``Params.m_p = an integer of
about 401 digits: must be a finite number > 0 (this integer is beyond the
floating-point range)``.  ``where`` names the field as the caller sees it
(``[sim].t_end`` with the file in front for a scenario file, ``sim.t_end`` for a
constructor).  The checks raise ``ValueError`` by default; the boundary layers pass
``error=ConfigError`` or ``UsageError`` (and their own ``show`` for TOML spelling).

Huge integers: ``float(10**400)`` raises ``OverflowError``, and ``math.isfinite(10**400)``
too; here they are a ``ValueError`` like any other out-of-range value.  NumPy scalars
count as real numbers; ``bool`` (and ``numpy.bool_``) does not.

This is the lowest layer: it imports nothing from wipcas.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Callable

__all__ = ["FINITE", "POSITIVE", "NONNEGATIVE", "UPRIGHT", "UPRIGHT_LIMIT", "NOISE_STD",
           "is_real", "finite_float", "show_value", "fail", "real", "finite", "positive",
           "nonnegative", "positive_or_inf", "in_range", "integer", "upright", "noise_std", "is_upright"]

#: What each rule allows, as the messages say it.
FINITE = "must be a finite number"
POSITIVE = "must be a finite number > 0"
NONNEGATIVE = "must be a finite number >= 0"
UPRIGHT = "must satisfy |theta| < pi/2 (upright)"
NOISE_STD = "must be a standard deviation >= 0, in the state's unit"
#: |theta| must stay below this for a state to count as upright (initial conditions), rad.
UPRIGHT_LIMIT = math.pi / 2

#: A note for a value that is not a number at all
NOT_A_NUMBER = "got {type}"
BEYOND_FLOAT = "this integer is beyond the floating-point range"
NOT_FINITE = "nan and inf are not allowed"


#: the exact types is_real accepts at once (a subclass such as bool goes the long way)
_PLAIN = frozenset((float, int))


def is_real(value: Any) -> bool:
    """``value`` is a real number: int, float or a NumPy integer/float scalar (any
    ``numbers.Real``), but not a bool."""
    if type(value) in _PLAIN:       # the usual case, without the ABC check (bool is not int here)
        return True
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and type(value).__name__ != "bool_")       # numpy.bool_, without importing numpy


def finite_float(value) -> float | None:
    """float(value) if that is finite, else None (NaN, +-inf, or an int too large for a
    float, where float() itself would raise OverflowError).  ``value`` must be a real number."""
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def show_value(value, limit: int = 60) -> str:
    """repr(value) for an error message: at most ``limit`` characters, then its length; an
    integer too long to print (Python's 4,300-digit limit) is described by its size."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 14_000:
        # beyond Python's 4,300-digit limit for int -> str
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1:,} digits"
    try:
        text = repr(value)
    except ValueError:           # e.g. a numpy object array of huge ints
        return f"a {type(value).__name__} that cannot be printed"
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


Show = Callable[[Any], str]


def fail(where: str, value: Any, allowed: str, note: str = "", *, show: Show = show_value,
         error: type[Exception] = ValueError) -> Exception:
    """The exception (not raised) for ``where = value``: ``allowed`` (and a ``note``)."""
    return error(f"{where} = {show(value)}: {allowed}" + (f" ({note})" if note else ""))


def _number(where, value, allowed, show, error, type_note) -> float:
    if not is_real(value):
        raise fail(where, value, allowed, NOT_A_NUMBER.format(type=type(value).__name__)
                   + type_note, show=show, error=error)
    x = finite_float(value)
    if x is None:
        big = isinstance(value, numbers.Integral)
        raise fail(where, value, allowed, BEYOND_FLOAT if big else NOT_FINITE,
                   show=show, error=error)
    return x


def real(where: str, value: Any, allowed: str = FINITE, *, show: Show = show_value,
         error: type[Exception] = ValueError, type_note: str = "") -> float:
    """float(value) for a finite real number; otherwise ``error`` naming ``where`` with
    ``allowed`` and why (not a number / beyond the float range / nan or inf).
    ``type_note`` is added to the "got <type>" note (e.g. how a file spells booleans)."""
    return _number(where, value, allowed, show, error, type_note)


finite = real


def positive(where: str, value: Any, allowed: str = POSITIVE, **kw) -> float:
    """A finite real number > 0, as float."""
    x = real(where, value, allowed, **kw)
    if not x > 0:
        raise fail(where, value, allowed, show=kw.get("show", show_value),
                   error=kw.get("error", ValueError))
    return x


def nonnegative(where: str, value: Any, allowed: str = NONNEGATIVE, **kw) -> float:
    """A finite real number >= 0, as float."""
    x = real(where, value, allowed, **kw)
    if not x >= 0:
        raise fail(where, value, allowed, show=kw.get("show", show_value),
                   error=kw.get("error", ValueError))
    return x


def positive_or_inf(where: str, value: Any, allowed: str = "must be a number > 0 (inf: no limit)",
                    **kw) -> float:
    """A limit: a real number > 0 or +inf (none), as float; NaN, numbers <= 0 and integers
    beyond the float range are refused."""
    show, error = kw.get("show", show_value), kw.get("error", ValueError)
    if not is_real(value):
        raise fail(where, value, allowed, NOT_A_NUMBER.format(type=type(value).__name__),
                   show=show, error=error)
    try:
        x = float(value)
    except OverflowError:
        raise fail(where, value, allowed, BEYOND_FLOAT, show=show, error=error) from None
    if not x > 0:                          # NaN too
        raise fail(where, value, allowed, show=show, error=error)
    return x


def in_range(where: str, value: Any, lo: float, hi: float, allowed: str | None = None,
             *, open_lo: bool = False, open_hi: bool = False, **kw) -> float:
    """A finite real number in [lo, hi] (open at either end if asked), as float."""
    if allowed is None:
        allowed = (f"must be a finite number with {lo:g} {'<' if open_lo else '<='} x "
                   f"{'<' if open_hi else '<='} {hi:g}")
    x = real(where, value, allowed, **kw)
    if not ((lo < x if open_lo else lo <= x) and (x < hi if open_hi else x <= hi)):
        raise fail(where, value, allowed, show=kw.get("show", show_value),
                   error=kw.get("error", ValueError))
    return x


def integer(where: str, value: Any, lo: int | None = None, hi: int | None = None,
            allowed: str | None = None, *, show: Show = show_value,
            error: type[Exception] = ValueError) -> int:
    """An int (not bool; NumPy integers accepted) with lo <= value <= hi (either bound may
    be None), as int."""
    if allowed is None:
        allowed = ("must be an integer" + ("" if lo is None else f" >= {lo}")
                   + ("" if hi is None else (" and" if lo is not None else "") + f" <= {hi}"))
    ok = is_real(value) and isinstance(value, numbers.Integral)
    if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise fail(where, value, allowed, show=show, error=error)
    return int(value)


def is_upright(theta: float) -> bool:
    """|theta| < pi/2 (a finite float)."""
    return abs(theta) < UPRIGHT_LIMIT


def upright(where: str, value: Any, allowed: str = UPRIGHT, **kw) -> float:
    """A finite tilt angle with |theta| < pi/2 (rad), as float."""
    x = real(where, value, allowed, **kw)
    if not is_upright(x):
        raise fail(where, value, allowed, show=kw.get("show", show_value),
                   error=kw.get("error", ValueError))
    return x


def noise_std(where: str, value: Any, allowed: str = NOISE_STD, **kw) -> float:
    """A sensor-noise standard deviation: a finite number >= 0 (the state's unit), as float."""
    return nonnegative(where, value, allowed, **kw)
