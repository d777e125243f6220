"""A vehicle from its geometry: masses and dimensions -> the lumped :class:`Params` (issue 16).

Users rarely know J_c, J_w or J_phi; they know masses and sizes.  The stated shapes:

* **body** (everything above the axle that pitches with theta): a uniform box of
  ``body_mass`` kg, ``body_depth`` (forward, x_b) by ``body_width`` (along the axle, y_b)
  by ``body_height`` (along the pendulum axis, z_b), whose centre of mass is
  ``com_height`` above the axle.  It is the paper's pendulum: m_p = body_mass,
  l = com_height, and its own inertia about its centre of mass goes into J_c (pitch,
  I_yy = m (depth^2 + height^2)/12) and J_v (yaw, I_zz = m (depth^2 + width^2)/12,
  evaluated upright: the model's T_c of (8) has a yaw inertia independent of theta).
* **axle mass** (motors, axle, brackets: ``axle_mass``): a thin uniform rod along the
  axle between the wheel centres, m_c = axle_mass; its pitch inertia is zero (a rod
  about its own axis) and its yaw inertia axle_mass d^2/12.
* **wheels**: uniform solid cylinders of ``wheel_mass``, ``wheel_radius`` and
  ``wheel_width``: J_w = m_w r^2/2 about the axle, I_d = m_w (3 r^2 + w^2)/12 about a
  diameter (in J_v, see :attr:`Params.J_phi`); ``track`` d between the wheel centres.

Then J_c = I_yy(body), J_v = I_zz(body) + m_c d^2/12 + 2 I_d and
J_phi = J_v + (m_w + J_w/r^2) d^2/2 (Section 2.3, after (18)).

:func:`check_geometry` refuses what no vehicle can be (lengths outside 1 mm - 10 m,
masses outside 1 g - 10 t, a centre of mass outside the body, wheels wider than the track)
with a message naming the field, its value, what is allowed and the likely cause (a wheel
radius of 40 reads as millimetres); :func:`geometry_warnings` lists what is possible but
suspicious.  General plausibility of a :class:`Params` (whatever its source) is
``wipcas.model.plausibility`` (issue 20), not here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from wipcas.model.params import Params

#: allowed lengths (m) and masses (kg)
LENGTH_RANGE = (1e-3, 10.0)
MASS_RANGE = (1e-3, 1e4)
#: fields that are lengths, in metres
LENGTHS = ("body_depth", "body_width", "body_height", "com_height", "wheel_radius",
           "wheel_width", "track")
MASSES = ("body_mass", "axle_mass", "wheel_mass")


@dataclass(frozen=True)
class VehicleGeometry:
    """Masses and dimensions of a WIP (SI units); shapes in the module docstring."""

    body_mass: float
    """Mass of the pitching body above the axle, kg (the pendulum's m_p)."""
    body_depth: float
    """Body size in the driving direction (x_b), m."""
    body_width: float
    """Body size along the axle (y_b), m."""
    body_height: float
    """Body size along the pendulum axis (z_b), m, measured from the axle."""
    com_height: float
    """Height of the body's centre of mass above the axle, m (the pendulum's l)."""
    axle_mass: float
    """Mass on the axle (motors, axle, brackets), a thin rod between the wheels, kg (m_c)."""
    wheel_mass: float
    """Mass of each wheel, kg (m_w)."""
    wheel_radius: float
    """Wheel radius, m (r)."""
    wheel_width: float
    """Width of each wheel (tyre), m."""
    track: float
    """Distance between the wheel centres along the axle, m (d)."""

    def __post_init__(self):
        check_geometry(self)

    def as_dict(self) -> dict[str, float]:
        """The geometry as {field name: value}, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _cause_length(name: str, v: float) -> str:
    if v > LENGTH_RANGE[1]:
        if v <= 1e4:
            return f" ({name} = {v:g} reads as millimetres: {v / 1000:g} m?)"
        return ""
    if v < LENGTH_RANGE[0] and v > 0:
        return f" ({name} = {v:g} reads as kilometres: {v * 1000:g} m?)"
    return ""


def check_geometry(geom: VehicleGeometry) -> None:
    """Raise ValueError naming the field, its value, what is allowed (and the likely
    cause) for a geometry no vehicle can have."""
    for name in LENGTHS + MASSES:
        v = getattr(geom, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"geometry.{name} = {v!r}: must be a finite number")
    for name in LENGTHS:
        v = getattr(geom, name)
        lo, hi = LENGTH_RANGE
        if not lo <= v <= hi:
            raise ValueError(f"geometry.{name} = {v:g}: must be a length in [{lo:g}, {hi:g}] m"
                             + _cause_length(name, v))
    for name in MASSES:
        v = getattr(geom, name)
        lo, hi = MASS_RANGE
        if not lo <= v <= hi:
            hint = f" ({name} = {v:g} reads as grams: {v / 1000:g} kg?)" if v > hi else ""
            raise ValueError(f"geometry.{name} = {v:g}: must be a mass in [{lo:g}, {hi:g}] kg" + hint)
    if geom.com_height > geom.body_height:
        raise ValueError(f"geometry.com_height = {geom.com_height:g}: must be <= body_height = "
                         f"{geom.body_height:g} m (the centre of mass lies inside the body)")
    if geom.wheel_width >= geom.track:
        raise ValueError(f"geometry.wheel_width = {geom.wheel_width:g}: must be < track = "
                         f"{geom.track:g} m (the wheels would overlap)")


def geometry_warnings(geom: VehicleGeometry) -> list[str]:
    """Possible but suspicious geometry, one line each (empty when nothing is suspicious)."""
    out = []
    if geom.wheel_radius > 1.0:
        out.append(f"geometry.wheel_radius = {geom.wheel_radius:g} m: a wheel over 1 m in radius; "
                   f"if it is in centimetres it is {geom.wheel_radius / 100:g} m")
    if geom.body_width > geom.track - geom.wheel_width:
        out.append(f"geometry.body_width = {geom.body_width:g} m is wider than the gap between the "
                   f"wheels ({geom.track - geom.wheel_width:g} m)")
    if geom.wheel_mass > geom.body_mass:
        out.append(f"geometry.wheel_mass = {geom.wheel_mass:g} kg: each wheel heavier than the body "
                   f"({geom.body_mass:g} kg)")
    if geom.com_height < 0.1 * geom.wheel_radius:
        out.append(f"geometry.com_height = {geom.com_height:g} m: the centre of mass is almost on the "
                   "axle (little to balance; is it the height above the ground?)")
    return out


def inertias(geom: VehicleGeometry) -> dict[str, float]:
    """J_w, I_d, J_c, J_v, J_phi (kg*m^2) of the stated shapes (module docstring)."""
    m, D, W, H = geom.body_mass, geom.body_depth, geom.body_width, geom.body_height
    r, d, mw = geom.wheel_radius, geom.track, geom.wheel_mass
    J_w = mw * r**2 / 2
    I_d = mw * (3 * r**2 + geom.wheel_width**2) / 12
    J_c = m * (D**2 + H**2) / 12
    J_v = m * (D**2 + W**2) / 12 + geom.axle_mass * d**2 / 12 + 2 * I_d
    J_phi = J_v + (mw + J_w / r**2) * d**2 / 2
    return {"J_w": J_w, "I_d": I_d, "J_c": J_c, "J_v": J_v, "J_phi": J_phi}


def params_from_geometry(geom: VehicleGeometry, g: float) -> Params:
    """The lumped :class:`Params` of a geometry (g in m/s^2)."""
    J = inertias(geom)
    # within what the masses and sizes allow (each inertia at most mass * extent^2)
    bounds = {"J_w": geom.wheel_mass * geom.wheel_radius**2,
              "J_c": geom.body_mass * (geom.body_depth**2 + geom.body_height**2) / 4}
    for k, b in bounds.items():
        if not 0 < J[k] <= b * (1 + 1e-12):
            raise ArithmeticError(f"{k} = {J[k]:g} kg*m^2 outside (0, {b:g}]")
    if J["J_v"] < 0:
        raise ArithmeticError(f"J_v = {J['J_v']:g} < 0")
    return Params(m_p=geom.body_mass, m_c=geom.axle_mass, m_w=geom.wheel_mass, J_w=J["J_w"],
                  J_phi=J["J_phi"], J_c=J["J_c"], r=geom.wheel_radius, l=geom.com_height,
                  d=geom.track, g=g)
