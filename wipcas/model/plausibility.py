"""Plausibility of a vehicle's parameters (issue 20, B3): the unit slips a new user makes.

:class:`~wipcas.model.params.Params` accepts any finite positive numbers.  Some of them are
almost certainly a unit slip: a 40 m wheel (r = 40 meant millimetres), a 2400 kg body (grams).
Others are physically impossible combinations: J_phi smaller than the wheels' own share, which
implies a negative J_v, or a wheel inertia above m_w r^2.

``check_plausible(params)`` returns warnings, one line each, naming the field, the value and
the likely cause.  ``check_units(params)`` raises :class:`ImplausibleUnits` when a value
looks like millimetres or grams: a run of it is meaningless (r = 40 tunes into a fall at
0.03 s).  The paper's own Section 6 numbers imply J_v = -2 kg m^2 and J_w = 6 m_w r^2; they
are recorded in the derivation report and not repeated here (``is_paper``).
"""
from __future__ import annotations

import numpy as np

from wipcas.model.params import Params

#: lengths (m) above this are read as millimetres when a thousandth of them is ordinary
MAX_LENGTH_M = 5.0
#: masses (kg) above this are read as grams when a thousandth of them is ordinary
MAX_MASS_KG = 500.0
LENGTHS = {"r": "wheel radius", "l": "distance from the axle to the centre of mass",
           "d": "track width"}
MASSES = {"m_p": "pendulum (body) mass", "m_c": "chassis mass", "m_w": "mass per wheel"}


class PlausibilityWarning(UserWarning):
    """A vehicle value that is possible to simulate but physically implausible."""


class ImplausibleUnits(ValueError):
    """A vehicle value that is almost certainly in millimetres or grams."""


def implied_J_v(p: Params) -> float:
    """J_v = J_phi - (m_w + J_w/r^2) d^2/2 (Section 2.3), kg m^2."""
    # numpy floats: extreme inputs (1e308, 1e-308) give inf or nan, not an exception
    with np.errstate(all="ignore"):
        r, d = np.float64(p.r), np.float64(p.d)
        return float(p.J_phi - 0.5 * (p.m_w + p.J_w / (r * r)) * (d * d))


def unit_slips(p: Params) -> list[str]:
    """The values that look like millimetres or grams, one sentence each."""
    out = []
    for k, what in LENGTHS.items():
        x = getattr(p, k)
        if x > MAX_LENGTH_M and x / 1000 <= MAX_LENGTH_M:
            out.append(f"{k} = {x:g} m: a {what} of {x:g} m; lengths are in metres, and this "
                       f"looks like millimetres (did you mean {k} = {x / 1000:g}?)")
    for k, what in MASSES.items():
        x = getattr(p, k)
        if x > MAX_MASS_KG and x / 1000 <= MAX_MASS_KG:
            out.append(f"{k} = {x:g} kg: a {what} of {x:g} kg; masses are in kilograms, and "
                       f"this looks like grams (did you mean {k} = {x / 1000:g}?)")
    return out


def check_plausible(p: Params) -> list[str]:
    """Warnings on ``p``: unit slips (as :func:`unit_slips`) and physically impossible
    combinations, each naming the field, the value and the likely cause."""
    out = unit_slips(p)
    jv = implied_J_v(p)
    if jv < 0:
        share = p.J_phi - jv
        out.append(f"J_phi = {p.J_phi:g} kg m^2: smaller than the wheels' own share "
                   f"(m_w + J_w/r^2) d^2/2 = {share:.3g} kg m^2, so J_v = {jv:.3g} kg m^2 < 0; "
                   "J_phi is the whole vehicle's yaw inertia about the vertical axis (wheels "
                   "included), not the body's alone, or a length/mass is in the wrong unit")
    with np.errstate(all="ignore"):
        ring = float(np.float64(p.m_w) * p.r * p.r)
    if p.J_w > ring * (1 + 1e-12):
        out.append(f"J_w = {p.J_w:g} kg m^2: above m_w r^2 = {ring:.3g} kg m^2, the "
                   "largest inertia a wheel whose mass lies within radius r can have (a thin "
                   "ring); a uniform disc has m_w r^2/2 (J_w is per wheel, about its axle)")
    return out


def is_paper(p: Params) -> bool:
    """True if ``p`` is the paper's Section 6 parameter set exactly."""
    return p == Params.paper()


def check_units(p: Params, where: str = "vehicle") -> None:
    """Raise :class:`ImplausibleUnits` (one line, naming the field) on a unit slip."""
    slips = unit_slips(p)
    if slips:
        raise ImplausibleUnits(f"{where}: " + "; ".join(slips))
