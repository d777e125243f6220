"""Physical parameters of the WIP vehicle, in the order of the parameter vector p.

p = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]   (SI units)

Values for ``Params.paper()`` come from Section 6 of Yue et al. (2015).  The
paper is silent on J_c and g; the choices made here are documented in the
README ("Parameter choices") and in ``generated/derivation_report.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from wipcas.base import validation
# re-exported: the one definition is in wipcas.base.validation
from wipcas.base.validation import finite_float, show_value  # noqa: F401

#: Field names in the order of the parameter vector p (one source of truth).
PARAM_NAMES: tuple[str, ...] = (
    "m_p", "m_c", "m_w", "J_w", "J_phi", "J_c", "r", "l", "d", "g",
)


@dataclass(frozen=True)
class Params:
    """Physical parameters.  All fields are required and strictly positive."""

    m_p: float
    """Mass of the inverted pendulum (point mass at distance l), kg.  A bob of finite
    size has an inertia of its own about its centre: it belongs in J_c (pitch) and in
    J_v, i.e. J_phi (yaw)."""
    m_c: float
    """Mass of the chassis (centre of mass on the wheel axle), kg."""
    m_w: float
    """Mass of each wheel, kg."""
    J_w: float
    """Moment of inertia of each wheel about its axle (Y axis), kg*m^2.  The wheel's
    inertia about a diameter, I_d, is not here: it is part of J_v (see J_phi)."""
    J_phi: float
    """Lumped yaw inertia J_phi of (16) at theta = 0:
    J_phi = J_v + (m_w + J_w/r^2) d^2 / 2, kg*m^2, where J_v (8) is everything that
    yaws with the vehicle about the vertical through the axle midpoint apart from
    the wheels' translation and spin: the chassis' yaw inertia, the bob's own yaw
    inertia about its centre, and the two wheels' diametral inertia 2 I_d.  (The
    chassis' roll and yaw inertias must be equal for T_c of (8) to hold at any theta.)
    ``wipcas.analysis.validate.RigidVehicle.params`` maps a rigid-body vehicle this way."""
    J_c: float
    """Moment of inertia about the wheel axle (Y axis) of everything that pitches
    with theta apart from the bob's point mass: the chassis' pitch inertia plus the
    bob's own inertia about its centre, kg*m^2 (J_theta = J_c + m_p l^2)."""
    r: float
    """Wheel radius, m."""
    l: float
    """Distance from the wheel axle to the pendulum's centre of gravity, m."""
    d: float
    """Distance between the two wheels along the axle (track width), m."""
    g: float
    """Gravitational acceleration, m/s^2."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = validation.positive(
                f"Params.{f.name}", getattr(self, f.name),
                f"must be a finite number > 0 ({_KIND[f.name]} must be strictly positive)")
            object.__setattr__(self, f.name, value)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls) -> "Params":
        """Section 6 values.  J_c and g are not given in the paper (see README)."""
        m_c, r = 5.0, 0.5
        return cls(
            m_p=3.0, m_c=m_c, m_w=1.0, J_w=1.5, J_phi=1.5,
            # Not in the paper: chassis taken as a uniform solid cylinder of the
            # wheel radius about the axle, J_c = m_c r^2 / 2.
            J_c=0.5 * m_c * r * r,
            r=r, l=1.0, d=1.0,
            g=9.81,  # not in the paper: standard gravity (rounded)
        )

    @classmethod
    def from_vector(cls, p) -> "Params":
        """Build from a length-10 vector in the order of PARAM_NAMES."""
        arr = np.asarray(p, dtype=float).ravel()
        if arr.shape != (len(PARAM_NAMES),):
            raise ValueError(
                f"parameter vector p: expected {len(PARAM_NAMES)} values "
                f"{list(PARAM_NAMES)}, got shape {np.asarray(p).shape}"
            )
        return cls(**dict(zip(PARAM_NAMES, arr.tolist())))

    @classmethod
    def from_mapping(cls, values: dict, where: str = "Params") -> "Params":
        """Build from a mapping keyed by field name; unknown or missing keys are errors."""
        unknown = sorted(set(values) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(
                f"{where}: unknown key(s) {unknown}; allowed keys are {list(PARAM_NAMES)}"
            )
        missing = [k for k in PARAM_NAMES if k not in values]
        if missing:
            raise ValueError(f"{where}: missing key(s) {missing}")
        return cls(**{k: values[k] for k in PARAM_NAMES})

    # ------------------------------------------------------------------ views
    def as_vector(self) -> np.ndarray:
        """The parameter vector p, in the order of PARAM_NAMES (a new array each call)."""
        return self._vector.copy()

    @cached_property
    def _vector(self) -> np.ndarray:
        """p, computed once per (frozen) instance, read-only."""
        v = np.array([getattr(self, k) for k in PARAM_NAMES], dtype=float)
        v.flags.writeable = False
        return v

    def as_dict(self) -> dict[str, float]:
        """The parameters as {name: value}, in PARAM_NAMES order."""
        return {k: getattr(self, k) for k in PARAM_NAMES}

    def replace(self, **changes: float) -> "Params":
        """A copy with some fields changed (validated again)."""
        unknown = sorted(set(changes) - set(PARAM_NAMES))
        if unknown:
            raise ValueError(f"Params.replace: unknown field(s) {unknown}; allowed {list(PARAM_NAMES)}")
        return Params(**{**self.as_dict(), **changes})

    # ------------------------------------------------------------------ derived quantities
    @property
    def m_v(self) -> float:
        """m_v = m_p + m_c + 2 m_w + 2 J_w / r^2 (Section 2.3), kg."""
        return self.m_p + self.m_c + 2.0 * self.m_w + 2.0 * self.J_w / self.r**2

    @property
    def J_theta(self) -> float:
        """J_theta = J_c + m_p l^2 (after (18)), kg*m^2."""
        return self.J_c + self.m_p * self.l**2

    @property
    def J_v(self) -> float:
        """Yaw inertia of chassis and pendulum implied by J_phi:
        J_v = J_phi - (m_w + J_w/r^2) d^2 / 2, kg*m^2.  Negative means the
        parameter set is physically inconsistent (see ``consistency_issues``)."""
        return self.J_phi - 0.5 * (self.m_w + self.J_w / self.r**2) * self.d**2

    def Omega(self, theta: float) -> float:
        """Omega(theta) = m_v J_theta - m_p^2 l^2 cos^2(theta) (after (18)), kg^2*m^2."""
        return self.m_v * self.J_theta - (self.m_p * self.l * math.cos(theta)) ** 2

    def consistency_issues(self) -> list[str]:
        """Physical-consistency findings (empty list if none).  Not errors: the
        paper's own Section 6 set has two of them."""
        issues = []
        if self.J_w > self.m_w * self.r**2:
            issues.append(
                f"J_w = {self.J_w:g} kg*m^2 exceeds m_w*r^2 = {self.m_w * self.r**2:g} kg*m^2, "
                "the largest inertia a wheel of mass m_w within radius r can have"
            )
        if self.J_v < 0:
            issues.append(
                f"J_phi = {self.J_phi:g} kg*m^2 implies J_v = J_phi - (m_w + J_w/r^2) d^2/2 "
                f"= {self.J_v:g} kg*m^2 < 0"
            )
        return issues


_KIND = {
    "m_p": "masses", "m_c": "masses", "m_w": "masses",
    "J_w": "inertias", "J_phi": "inertias", "J_c": "inertias",
    "r": "lengths", "l": "lengths", "d": "lengths", "g": "gravity",
}

assert tuple(f.name for f in fields(Params)) == PARAM_NAMES
