"""Reference trajectories for the WIP trajectory planner (Yue et al. 2015, Sections 3 and 6).

Every trajectory yields the reference posture ``q_d = [x_d, y_d, phi_d]`` of
Section 3.1 together with the reference velocities ``v_d``, ``omega_d`` used by
the planner (21), and their time derivatives ``v_d_dot``, ``omega_d_dot`` needed
by the velocity controllers (Section 5).

Apart from ``paper_printed`` the references are *nonholonomic*: the reference
vehicle moves like a unicycle,

    x_d' = v_d cos(phi_d),   y_d' = v_d sin(phi_d),   phi_d' = omega_d,

with ``phi_d`` the heading of the velocity ``(x_d', y_d')``,
``v_d = |(x_d', y_d')|`` and ``omega_d = (x_d' y_d'' - y_d' x_d'') / (x_d'^2 + y_d'^2)``.
This is what the derivation of the error dynamics (20) from (19) assumes.
``phi_d`` is given in closed form and is continuous in ``t`` (unwrapped): no
``atan2`` branch jump ever occurs.

Kinds and keys (all values must be finite real numbers; ``bool`` is rejected):

``circle``        ``radius`` [m] > 0, ``omega`` [rad/s] != 0.
                  x_d = R cos(w t), y_d = R sin(w t), phi_d = w t + sign(w) pi/2,
                  v_d = R |w|, omega_d = w.
``line``          ``speed`` [m/s] > 0, ``heading`` [rad].
                  Starts at the origin: x_d = s t cos(h), y_d = s t sin(h), phi_d = h,
                  v_d = s, omega_d = 0.
``figure8``       ``size`` [m] = a > 0, ``omega`` [rad/s] > 0.
                  x_d = a sin(w t), y_d = a sin(w t) cos(w t).
``paper_printed`` ``radius`` [m] > 0, ``omega`` [rad/s] != 0.  The Section 6
                  reference exactly as printed (see :func:`_paper_printed`);
                  it is *not* consistent with the unicycle kinematics.
``sequence``      ``blend`` [s] > 0, ``heading`` [rad] (start heading, from the origin)
                  and ``segments`` (1 to 16 of line, arc, turn, stop), driven one after
                  the other with blended joins: :mod:`wipcas.control.sequence`.

All symbolic work is done with CasADi ``SX`` so that :meth:`Trajectory.function`
can be code-generated to C.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from wipcas.base import validation
from wipcas.control import sequence as _seq
from wipcas.control.sequence import Segment, SegmentError

__all__ = [
    "REF_NAMES",
    "TrajectoryKind",
    "Trajectory",
    "make_trajectory",
    "initial_posture",
    "start_posture",
    "key_names",
    "trajectory_function",
    "Segment",
    "SegmentError",
]

#: Order of the entries of the reference vector returned by :meth:`Trajectory.function`.
REF_NAMES: tuple[str, ...] = (
    "x_d", "y_d", "phi_d", "v_d", "omega_d", "v_d_dot", "omega_d_dot",
)
_REF_INDEX = {name: i for i, name in enumerate(REF_NAMES)}


class TrajectoryKind(str, Enum):
    """The available reference trajectories (values are the strings accepted by
    :func:`make_trajectory`)."""

    CIRCLE = "circle"
    LINE = "line"
    FIGURE8 = "figure8"
    PAPER_PRINTED = "paper_printed"
    SEQUENCE = "sequence"


# --------------------------------------------------------------------------- keys
@dataclass(frozen=True)
class _KeySpec:
    name: str
    unit: str
    rule: str  # "positive" | "nonzero" | "any"

    def describe(self) -> str:
        allowed = {
            "positive": "a finite real number > 0",
            "nonzero": "a finite real number != 0",
            "any": "a finite real number",
        }[self.rule]
        return f"{self.name} [{self.unit}]: {allowed}"


_KEYS: dict[TrajectoryKind, tuple[_KeySpec, ...]] = {
    TrajectoryKind.CIRCLE: (
        _KeySpec("radius", "m", "positive"),
        _KeySpec("omega", "rad/s", "nonzero"),
    ),
    TrajectoryKind.LINE: (
        _KeySpec("speed", "m/s", "positive"),
        _KeySpec("heading", "rad", "any"),
    ),
    TrajectoryKind.FIGURE8: (
        _KeySpec("size", "m", "positive"),
        _KeySpec("omega", "rad/s", "positive"),
    ),
    TrajectoryKind.PAPER_PRINTED: (
        _KeySpec("radius", "m", "positive"),
        _KeySpec("omega", "rad/s", "nonzero"),
    ),
    # plus ``segments`` (Trajectory.segments), which is not a number
    TrajectoryKind.SEQUENCE: (
        _KeySpec("blend", "s", "positive"),
        _KeySpec("heading", "rad", "any"),
    ),
}


def _allowed_kinds() -> str:
    return ", ".join(repr(k.value) for k in TrajectoryKind)


def _coerce_kind(kind: Any) -> TrajectoryKind:
    if isinstance(kind, TrajectoryKind):
        return kind
    if isinstance(kind, str):
        for k in TrajectoryKind:
            if kind == k.value:
                return k
    raise ValueError(
        f"kind={kind!r} is not a known trajectory kind; allowed kinds: {_allowed_kinds()}"
    )


_is_real = validation.is_real


def _check_key(kind: TrajectoryKind, spec: _KeySpec, value: Any) -> float:
    where = f"{kind.value} trajectory: key {spec.name!r}"
    if not _is_real(value):
        raise ValueError(
            f"{where} = {value!r} (type {type(value).__name__}) is not a real number; "
            f"allowed: {spec.describe()} (bool is not accepted)"
        )
    try:
        x = float(value)
    except OverflowError:
        raise ValueError(f"{where} = {str(value)[:40]}... ({len(str(value))} digits) is beyond "
                         f"the floating-point range; allowed: {spec.describe()}") from None
    if not math.isfinite(x):
        raise ValueError(f"{where} = {value!r} is not finite; allowed: {spec.describe()}")
    if spec.rule == "positive" and not x > 0.0:
        raise ValueError(f"{where} = {value!r} is out of range; allowed: {spec.describe()}")
    if spec.rule == "nonzero" and x == 0.0:
        raise ValueError(f"{where} = {value!r} is out of range; allowed: {spec.describe()}")
    return x


def _check_keys(kind: TrajectoryKind, keys: Mapping[str, Any]) -> dict[str, float]:
    specs = _KEYS[kind]
    allowed = "; ".join(s.describe() for s in specs)
    names = {s.name for s in specs}
    for name in keys:
        if name not in names:
            raise ValueError(
                f"{kind.value} trajectory: unknown key {name!r} = {keys[name]!r}; "
                f"allowed keys: {allowed}"
            )
    out: dict[str, float] = {}
    for spec in specs:
        if spec.name not in keys:
            raise ValueError(
                f"{kind.value} trajectory: missing key {spec.name!r}; "
                f"required keys: {allowed}"
            )
        out[spec.name] = _check_key(kind, spec, keys[spec.name])
    return out


# --------------------------------------------------------------------------- references
# Each builder maps a scalar SX symbol t and the kind's keys (SX symbols) to the seven
# entries of REF_NAMES.
_Builder = Callable[[ca.SX, Mapping[str, float]], dict[str, ca.SX]]


def _with_rates(t: ca.SX, ref: dict[str, ca.SX]) -> dict[str, ca.SX]:
    """Add v_d_dot and omega_d_dot as CasADi derivatives of v_d and omega_d."""
    ref["v_d_dot"] = ca.jacobian(ref["v_d"], t)
    ref["omega_d_dot"] = ca.jacobian(ref["omega_d"], t)
    return ref


def _circle(t: ca.SX, k: Mapping[str, float]) -> dict[str, ca.SX]:
    """Circle of radius R about the origin, traversed at angular rate w.

    (x_d', y_d') = R w (-sin wt, cos wt) = R|w| (cos, sin)(wt + sign(w) pi/2),
    hence phi_d = wt + sign(w) pi/2 (counter-clockwise for w > 0, clockwise for
    w < 0), v_d = R|w| and omega_d = w.
    """
    R, w = k["radius"], k["omega"]
    u = w * t
    return _with_rates(t, {
        "x_d": R * ca.cos(u),
        "y_d": R * ca.sin(u),
        "phi_d": u + ca.sign(w) * (math.pi / 2.0),
        "v_d": R * ca.fabs(w),
        "omega_d": w,
    })


def _line(t: ca.SX, k: Mapping[str, float]) -> dict[str, ca.SX]:
    """Straight line through the origin at constant speed s and heading h."""
    s, h = k["speed"], k["heading"]
    return _with_rates(t, {
        "x_d": s * ca.cos(h) * t,
        "y_d": s * ca.sin(h) * t,
        "phi_d": h,
        "v_d": s,
        "omega_d": ca.SX(0.0),
    })


def _figure8(t: ca.SX, k: Mapping[str, float]) -> dict[str, ca.SX]:
    """Lemniscate of Gerono: x_d = a sin(u), y_d = a sin(u) cos(u), u = w t.

    (x_d', y_d') = a w (cos u, cos 2u).  The speed never vanishes: with
    c = cos^2 u, |.|^2 = a^2 w^2 (c + (2c - 1)^2) >= (7/16) a^2 w^2, so
    v_d >= (sqrt 7 / 4) a w > 0.

    omega_d = (x'y'' - y'x'') / (x'^2 + y'^2)
            = -w sin u (1 + 2 cos^2 u) / (cos^2 u + cos^2 2u).
    It vanishes only at sin u = 0, where the heading is pi/4 (u = 0 mod 2pi)
    or -5pi/4 (u = pi mod 2pi); so the unwrapped heading stays in
    [-5pi/4, pi/4] (the curve has turning number 0).  Rotating the velocity
    by +pi/2, i.e. using the vector (-y', x'), puts its angle into
    [-3pi/4, 3pi/4], away from the atan2 branch cut (that vector is on the cut
    only if x' = 0 and -y' < 0, but x' = 0 means cos 2u = -1, i.e. -y' > 0).
    Hence phi_d = atan2(cos u, -cos 2u) - pi/2 is continuous for all t.
    """
    a, w = k["size"], k["omega"]
    u = w * t
    cu, c2u, su = ca.cos(u), ca.cos(2.0 * u), ca.sin(u)
    den = cu * cu + c2u * c2u
    return _with_rates(t, {
        "x_d": a * su,
        "y_d": a * su * cu,
        "phi_d": ca.atan2(cu, -c2u) - math.pi / 2.0,
        "v_d": a * w * ca.sqrt(den),
        "omega_d": -w * su * (1.0 + 2.0 * cu * cu) / den,
    })


def _paper_printed(t: ca.SX, k: Mapping[str, float]) -> dict[str, ca.SX]:
    """The Section 6 reference exactly as printed (Yue et al. 2015, Section 6).

    x_d = R cos(w t), y_d = R sin(w t), phi_d = w t,
    v_d = sqrt(x_d^2 + y_d^2) (= R), omega_d = phi_d' = w,
    v_d_dot = 0, omega_d_dot = 0.

    This is known to be inconsistent with the unicycle kinematics assumed when
    deriving (20) from (19): along this path the speed is R|w|, not R (the
    printed v_d is the distance from the origin), and the heading of the
    velocity is w t + pi/2, not w t.  Use ``circle`` for the consistent version.
    """
    R, w = k["radius"], k["omega"]
    u = w * t
    x_d, y_d = R * ca.cos(u), R * ca.sin(u)
    return {
        "x_d": x_d,
        "y_d": y_d,
        "phi_d": u,
        "v_d": ca.sqrt(x_d * x_d + y_d * y_d),
        "omega_d": w,
        # d/dt sqrt(R^2) = 0 exactly; not the round-off of a CasADi derivative.
        "v_d_dot": ca.SX(0.0),
        "omega_d_dot": ca.SX(0.0),
    }


_BUILDERS: dict[TrajectoryKind, _Builder] = {
    TrajectoryKind.CIRCLE: _circle,
    TrajectoryKind.LINE: _line,
    TrajectoryKind.FIGURE8: _figure8,
    TrajectoryKind.PAPER_PRINTED: _paper_printed,
}


def _check_time(t: Any) -> Any:
    if isinstance(t, (ca.SX, ca.MX, ca.DM)):
        if not t.is_scalar():
            raise ValueError(
                f"t has shape {t.shape}; allowed: a scalar (1x1) CasADi expression "
                "or a finite real number (use Trajectory.evaluate for arrays)"
            )
        return t
    if isinstance(t, np.ndarray) and t.size == 1 and t.dtype.kind in "iuf":
        t = t.reshape(()).item()
    if not _is_real(t) or not math.isfinite(float(t)):
        raise ValueError(
            f"t = {t!r} (type {type(t).__name__}); allowed: a scalar SX/MX/DM "
            "or a finite real number (bool is not accepted)"
        )
    return float(t)


# --------------------------------------------------------------------------- Trajectory
@dataclass(frozen=True)
class Trajectory:
    """A validated reference trajectory.

    ``kind`` is a :class:`TrajectoryKind` (a plain string is accepted and
    converted); ``keys`` is a read-only mapping of the kind's keys to floats.
    Construct with :func:`make_trajectory` or directly, e.g.
    ``Trajectory("circle", {"radius": 2.0, "omega": 0.5})``; both validate.
    A ``sequence`` also has ``segments`` (a tuple of :class:`Segment`; given as
    ``segments=`` or as the key ``"segments"``, a list of mappings such as
    ``{"kind": "line", "length": 2.0, "speed": 0.5}``); every other kind has none.
    """

    kind: TrajectoryKind
    keys: Mapping[str, float] = field(hash=False)
    segments: tuple[Segment, ...] = ()

    def __post_init__(self) -> None:
        kind = _coerce_kind(self.kind)
        if not isinstance(self.keys, Mapping):
            raise ValueError(
                f"keys = {self.keys!r} (type {type(self.keys).__name__}); "
                "allowed: a mapping of key names to real numbers"
            )
        keys = dict(self.keys)
        segments = keys.pop("segments", self.segments)
        if kind is TrajectoryKind.SEQUENCE:
            if "segments" not in self.keys and not self.segments:
                raise ValueError("sequence trajectory: missing key 'segments'; required: an "
                                 "array of 1 to 16 segments (line, arc, turn, stop)")
            checked = _check_keys(kind, keys)
            segments = _seq.parse_segments(segments, checked["blend"])
        else:
            if segments:
                raise ValueError(f"{kind.value} trajectory: unknown key 'segments'; only a "
                                 "sequence trajectory has segments")
            checked = _check_keys(kind, keys)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "keys", MappingProxyType(checked))
        object.__setattr__(self, "segments", tuple(segments))

    def __reduce__(self):  # mappingproxy is not picklable; rebuild (and revalidate)
        return (Trajectory, (self.kind, dict(self.keys), self.segments))

    def duration(self) -> float:
        """When a sequence's last segment ends (s); ``inf`` for the periodic and endless kinds."""
        if self.kind is TrajectoryKind.SEQUENCE:
            return _seq.total_duration(self.segments)
        return math.inf

    def end_pose(self) -> tuple[float, float, float]:
        """(x_d, y_d, phi_d) when a sequence's last segment ends (m, m, rad)."""
        if self.kind is not TrajectoryKind.SEQUENCE:
            raise ValueError(f"{self.kind.value} trajectory has no end; only a sequence has one")
        return _seq.end_pose(self.segments, self.keys["blend"], self.keys["heading"])

    # -- symbolic core --------------------------------------------------------------
    @cached_property
    def _function(self) -> ca.Function:
        t = ca.SX.sym("t")
        ref = trajectory_function(self.kind)(t, ca.DM(self.param_vector()))
        return ca.Function("wip_reference", [t], [ref], ["t"], ["ref"])

    @cached_property
    def _start(self) -> tuple[float, float, float]:
        """(x_d, y_d, phi_d) at t = 0, numeric (what :func:`initial_posture` reads; one
        CasADi call per trajectory instead of one per run)."""
        ref = self._function(0.0).full().ravel()
        return tuple(float(ref[_REF_INDEX[n]]) for n in ("x_d", "y_d", "phi_d"))

    def key_names(self) -> tuple[str, ...]:
        """The kind's keys, in the order of :meth:`param_vector`."""
        return key_names(self.kind)

    def param_vector(self) -> np.ndarray:
        """The numeric key vector k of :func:`trajectory_function` (a sequence: its piece
        table, :func:`wipcas.control.sequence.piece_table`); a new array each call."""
        return self._k.copy()

    @cached_property
    def _k(self) -> np.ndarray:
        """:meth:`param_vector`, computed once per (frozen) instance, read-only."""
        if self.kind is TrajectoryKind.SEQUENCE:
            k = np.array(_seq.piece_table(self.segments, self.keys["blend"], self.keys["heading"]),
                         dtype=float)
        else:
            k = np.array([self.keys[name] for name in self.key_names()], dtype=float)
        k.flags.writeable = False
        return k

    def function(self) -> ca.Function:
        """``casadi.Function('wip_reference', [t], [ref], ['t'], ['ref'])``.

        ``t`` is a scalar, ``ref`` the 7x1 vector ordered as :data:`REF_NAMES`.
        Built from SX, so it can be code-generated.
        """
        return self._function

    def reference(self, t: Any) -> dict[str, Any]:
        """The reference at time ``t`` as a dict ``name -> CasADi expression``.

        ``t`` may be a scalar ``SX``/``MX``/``DM`` or a finite real number; the
        values are of the matching CasADi type (``DM`` for numbers).
        """
        t = _check_time(t)
        vec = self._function(t)
        return {name: vec[i] for i, name in enumerate(REF_NAMES)}

    def evaluate(self, t_array: Any) -> dict[str, np.ndarray]:
        """Evaluate numerically on an array of times; returns ``name -> ndarray``
        with the shape of ``t_array``."""
        try:
            ts = np.asarray(t_array, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"t_array = {t_array!r}; allowed: an array-like of finite real numbers"
            ) from None
        if ts.ndim > 1:
            raise ValueError(
                f"t_array has shape {ts.shape}; expected a 1-D array of times (N,) or a scalar"
            )
        if np.asarray(t_array).dtype.kind == "b":
            raise ValueError(
                f"t_array = {t_array!r} is boolean; allowed: an array-like of finite real numbers"
            )
        if not np.all(np.isfinite(ts)):
            raise ValueError(
                f"t_array contains non-finite values ({ts[~np.isfinite(ts)][:3]!r}...); "
                "allowed: finite real numbers"
            )
        flat = ts.reshape(-1)
        if flat.size == 0:
            return {name: np.zeros(ts.shape) for name in REF_NAMES}
        out = np.asarray(self._function.map(flat.size)(flat.reshape(1, -1)))
        return {name: out[i].reshape(ts.shape) for i, name in enumerate(REF_NAMES)}


def key_names(kind: TrajectoryKind | str) -> tuple[str, ...]:
    """The keys of ``kind`` in the order of the input k of :func:`trajectory_function`
    (a sequence: blend, heading and its piece table, fixed size)."""
    kind = _coerce_kind(kind)
    if kind is TrajectoryKind.SEQUENCE:
        return _seq.sequence_key_names()
    return tuple(s.name for s in _KEYS[kind])


_KIND_FUNCTIONS: dict[TrajectoryKind, ca.Function] = {}


def trajectory_function(kind: TrajectoryKind | str) -> ca.Function:
    """``casadi.Function('wip_reference_<kind>', [t, k], [ref])``: the reference of ``kind``
    with its keys ``k`` (order :func:`key_names`) an input, ``ref`` ordered as
    :data:`REF_NAMES`.  Built once per kind, from SX (code-generatable)."""
    kind = _coerce_kind(kind)
    if kind not in _KIND_FUNCTIONS:
        names = key_names(kind)
        t = ca.SX.sym("t")
        k = ca.SX.sym("k", len(names))
        if kind is TrajectoryKind.SEQUENCE:
            ref = _with_rates(t, _seq.reference_expr(t, k))
        else:
            ref = _BUILDERS[kind](t, {name: k[i] for i, name in enumerate(names)})
        vec = ca.densify(ca.vertcat(*[ca.SX(ref[name]) for name in REF_NAMES]))
        _KIND_FUNCTIONS[kind] = ca.Function(f"wip_reference_{kind.value}", [t, k], [vec],
                                            ["t", "k"], ["ref"])
    return _KIND_FUNCTIONS[kind]


def make_trajectory(kind: TrajectoryKind | str, **keys: Any) -> Trajectory:
    """Build a validated :class:`Trajectory` of ``kind`` with the given keys.

    ``make_trajectory("circle", radius=2.0, omega=0.5)``.  Unknown kinds,
    unknown or missing keys, non-numbers (including ``bool``), non-finite or
    out-of-range values raise ``ValueError`` naming the key, the value and the
    allowed range.
    """
    return Trajectory(_coerce_kind(kind), keys)


def _check_real(name: str, value: Any) -> float:
    try:
        finite = _is_real(value) and math.isfinite(float(value))
    except OverflowError:
        finite = False
    if not finite:
        raise ValueError(
            f"{name} = {value!r} (type {type(value).__name__}); "
            "allowed: a finite real number (bool is not accepted)"
        )
    return float(value)


def initial_posture(traj: Trajectory, x_e0: float, y_e0: float,
                    phi_e0: float) -> tuple[float, float, float]:
    """Vehicle posture ``(x, y, phi)`` at t = 0 with the posture errors
    ``(x_e0, y_e0, phi_e0)`` of eq (19) relative to ``traj`` at t = 0.

    Inverting (19) (the rotation matrix is orthogonal):
    phi = phi_d - phi_e,
    [x, y] = [x_d, y_d] - R(phi) [x_e, y_e],  R(phi) = [[cos, -sin], [sin, cos]].
    """
    if not isinstance(traj, Trajectory):
        raise ValueError(
            f"traj = {traj!r} (type {type(traj).__name__}); allowed: a Trajectory "
            "(see make_trajectory)"
        )
    return start_posture(traj, _check_real("x_e0", x_e0), _check_real("y_e0", y_e0),
                         _check_real("phi_e0", phi_e0))


def start_posture(traj: Trajectory, x_e: float, y_e: float, phi_e: float):
    """:func:`initial_posture` for values already checked (a Scenario's ``Initial`` is
    validated when it is made): the same numbers, without the checks."""
    x_d, y_d, phi_d = traj._start
    phi = phi_d - phi_e
    c, s = math.cos(phi), math.sin(phi)
    return (x_d - (c * x_e - s * y_e), y_d - (s * x_e + c * y_e), phi)
