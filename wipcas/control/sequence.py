"""The ``sequence`` reference: segments (line, arc, turn in place, stop) driven one after the
other, unicycle-consistent everywhere, joins blended (issue 20, B11; docs/trajectories-sequence.md).

Segments and their fields (radians for angles; a positive angle turns left, i.e.
counter-clockwise seen from above)::

    {kind = "line", length = L [m] > 0, speed = s [m/s] > 0}
    {kind = "arc",  radius = R [m] > 0, angle = a [rad] != 0, speed = s [m/s] > 0}
    {kind = "turn", angle = a [rad] != 0, rate = r [rad/s] > 0}     # turn in place
    {kind = "stop", duration = T [s] > 0}

Each segment i is a *nominal* constant pair (v_i, w_i) held for a duration T_i:
line (s, 0, L/s), arc (s, sign(a) s/R, R|a|/s), turn (0, sign(a) r, |a|/r), stop (0, 0, T).
A real robot cannot jump speed or yaw rate, so at each join time J_i the pair is blended over
the window [J_i - b/2, J_i + b/2] (``blend`` = b, s) with the quintic smooth step
S(u) = 10u^3 - 15u^4 + 6u^5, u = (t - J_i + b/2)/b:

    v_d = v_{i-1} + (v_i - v_{i-1}) S(u),   omega_d = w_{i-1} + (w_i - w_{i-1}) S(u).

S is symmetric (S(u) + S(1 - u) = 1), so the blend covers exactly the distance and the heading
change of the unblended steps: a 90 degree turn still turns 90 degrees and a 2 m line still
covers 2 m, but the path is rounded within b/2 of a join.  v_d, omega_d are C^2 in time;
|v_d'| <= (15/8) |Delta v| / b and |omega_d'| <= (15/8) |Delta w| / b (the acceleration bound).

The posture follows by integrating the unicycle: phi_d = phi_0 + w_a s + Delta w b I(u) with
I(u) = int_0^u S (closed form), and (x_d, y_d) in closed form on the constant parts (lines,
arcs, points) and by a 12-node Gauss-Legendre rule inside a blend window (there the path is
a clothoid-like curve without a closed form; the rule is exact to round-off for the smooth
integrand of one window, see the tests).  The reference starts at the origin with heading
``heading`` (rad) and, after the last segment, holds the last segment's motion (end with a
stop to stay put).  Every segment must last at least ``blend`` (so windows do not overlap).

The CasADi graph takes a key vector k of fixed size (MAX_SEGMENTS segments; unused pieces
padded), so any sequence reuses one compiled closed loop.  k is the *piece table*: the
sequence cut into constant pieces and blend windows, each with its start time and start
posture (computed here in NumPy with the same formulas), see :func:`piece_table`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, Mapping

import casadi as ca
import numpy as np

from wipcas.base import validation

__all__ = ["MAX_SEGMENTS", "SegmentKind", "Segment", "SegmentError", "parse_segments",
           "PIECE_FIELDS", "N_PIECES", "sequence_key_names", "piece_table", "reference_expr",
           "end_pose", "total_duration"]

#: Most segments a sequence may have (the compiled key vector has room for this many).
MAX_SEGMENTS = 16
#: The pieces of the table: MAX_SEGMENTS constant parts and MAX_SEGMENTS - 1 blends.
N_PIECES = 2 * MAX_SEGMENTS - 1
#: Entries of one piece of k: start time (s), start posture (m, m, rad), speeds before and
#: after (m/s), yaw rates before and after (rad/s), 1 for a blend window / 0 for a constant part.
PIECE_FIELDS = ("t0", "x0", "y0", "phi0", "v_a", "v_b", "w_a", "w_b", "blend")
#: Gauss-Legendre nodes used inside a blend window.
GAUSS_NODES = 12
#: Start time (s) of an unused piece: finite (it must survive float32 firmware), never reached.
PAD_T0 = 1e30
_XI, _WQ = np.polynomial.legendre.leggauss(GAUSS_NODES)


class SegmentKind(str, Enum):
    """The kinds of segment of a ``sequence`` trajectory."""

    LINE = "line"
    ARC = "arc"
    TURN = "turn"
    STOP = "stop"


# field -> (unit, rule, what); rule "positive" or "nonzero"
_FIELDS: dict[SegmentKind, dict[str, tuple[str, str, str]]] = {
    SegmentKind.LINE: {"length": ("m", "positive", "distance driven"),
                       "speed": ("m/s", "positive", "forward speed")},
    SegmentKind.ARC: {"radius": ("m", "positive", "radius of the arc"),
                      "angle": ("rad", "nonzero", "heading change, > 0 turns left"),
                      "speed": ("m/s", "positive", "forward speed")},
    SegmentKind.TURN: {"angle": ("rad", "nonzero", "heading change, > 0 turns left"),
                       "rate": ("rad/s", "positive", "yaw rate magnitude")},
    SegmentKind.STOP: {"duration": ("s", "positive", "time standing still")},
}
_RULE_TEXT = {"positive": "must be a finite number > 0", "nonzero": "must be a finite number != 0"}


class SegmentError(ValueError):
    """A bad segment; ``where`` is e.g. ``segments[2].radius``, ``value`` the value given
    (``missing`` True when there is none) and ``allowed`` what is allowed."""

    def __init__(self, where: str, value: Any, allowed: str):
        self.where, self.value, self.allowed = where, value, allowed
        self.missing = value is _MISSING
        shown = "(missing)" if self.missing else validation.show_value(value)
        super().__init__(f"trajectory.{where} = {shown}: {allowed}")


_MISSING = object()


@dataclass(frozen=True)
class Segment:
    """One segment of a sequence: ``kind`` and its fields (the others None); see the module
    docstring for the fields, units and rules.  Build with :func:`parse_segments`."""

    kind: SegmentKind
    length: float | None = None
    """line: distance, m."""
    speed: float | None = None
    """line, arc: forward speed, m/s."""
    radius: float | None = None
    """arc: radius, m."""
    angle: float | None = None
    """arc, turn: heading change, rad (> 0 left / counter-clockwise)."""
    rate: float | None = None
    """turn: yaw rate magnitude, rad/s."""
    duration: float | None = None
    """stop: time standing still, s."""

    def as_dict(self) -> dict[str, Any]:
        """``{"kind": ..., field: value}`` with this kind's fields only (the TOML spelling)."""
        return {"kind": self.kind.value,
                **{name: getattr(self, name) for name in _FIELDS[self.kind]}}

    def nominal(self) -> tuple[float, float, float]:
        """(v [m/s], omega [rad/s], duration [s]) of the unblended segment."""
        k = self.kind
        if k is SegmentKind.LINE:
            return self.speed, 0.0, self.length / self.speed
        if k is SegmentKind.ARC:
            return (self.speed, math.copysign(self.speed / self.radius, self.angle),
                    self.radius * abs(self.angle) / self.speed)
        if k is SegmentKind.TURN:
            return 0.0, math.copysign(self.rate, self.angle), abs(self.angle) / self.rate
        return 0.0, 0.0, self.duration


def _segment(i: int, item: Any) -> Segment:
    where = f"segments[{i}]"
    if isinstance(item, Segment):
        item = item.as_dict()
    if not isinstance(item, Mapping):
        raise SegmentError(where, item, "must be a table such as {kind = \"line\", length = 1.0, "
                                        "speed = 0.5}")
    kinds = [k.value for k in SegmentKind]
    if "kind" not in item:
        raise SegmentError(f"{where}.kind", _MISSING, f"required; one of {kinds}")
    kind = next((k for k in SegmentKind if item["kind"] == k.value), None)
    if kind is None or not isinstance(item["kind"], str):
        raise SegmentError(f"{where}.kind", item["kind"], f"unknown segment kind; one of {kinds}")
    spec = _FIELDS[kind]
    need = ", ".join(f"{n} [{u}]" for n, (u, _, _) in spec.items())
    for name in item:
        if name != "kind" and name not in spec:
            raise SegmentError(f"{where}.{name}", item[name],
                               f"not a field of a {kind.value} segment; its fields: {need}")
    values = {}
    for name, (unit, rule, what) in spec.items():
        if name not in item:
            raise SegmentError(f"{where}.{name}", _MISSING,
                               f"required for a {kind.value} segment ({what}, {unit}); its fields: {need}")
        v = item[name]
        x = validation.finite_float(v) if validation.is_real(v) else None
        if x is None or (rule == "positive" and not x > 0) or (rule == "nonzero" and x == 0):
            raise SegmentError(f"{where}.{name}", v, f"{_RULE_TEXT[rule]} ({what}, {unit})")
        values[name] = x
    return Segment(kind, **values)


def parse_segments(items: Any, blend: float) -> tuple[Segment, ...]:
    """Validated segments from a list of mappings (or Segments); ``blend`` (s) is the
    sequence's blend time, which every segment must last at least.  Raises
    :class:`SegmentError` naming ``segments[i].field`` (i counted from 0)."""
    if isinstance(items, (str, bytes, Mapping)) or not hasattr(items, "__len__"):
        raise SegmentError("segments", items, "must be an array of segment tables, e.g. "
                                              "[{kind = \"line\", length = 1.0, speed = 0.5}]")
    if not 1 <= len(items) <= MAX_SEGMENTS:
        raise SegmentError("segments", f"{len(items)} segments",
                           f"must have 1 to {MAX_SEGMENTS} segments (MAX_SEGMENTS)")
    segs = tuple(_segment(i, item) for i, item in enumerate(items))
    for i, seg in enumerate(segs):
        T = seg.nominal()[2]
        if T < blend:
            raise SegmentError(f"segments[{i}]", seg.as_dict(),
                               f"lasts {T:.6g} s, shorter than blend = {blend:g} s; every segment "
                               "must last at least the blend time (lengthen it, slow it down or "
                               "reduce blend)")
    return segs


# --------------------------------------------------------------------------- the piece table
def sequence_key_names() -> tuple[str, ...]:
    """Names of the entries of k for a sequence: blend, heading, then the piece table."""
    return ("blend", "heading") + tuple(f"piece{j}.{f}" for j in range(N_PIECES)
                                       for f in PIECE_FIELDS)


def _smooth(u):
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _smooth_integral(u):
    return u ** 4 * (2.5 + u * (-3.0 + u))


def _sinc_terms(th):
    """(sin th / th, (1 - cos th) / th), safe at th = 0 (NumPy or CasADi)."""
    if isinstance(th, (ca.SX, ca.MX)):
        small = ca.fabs(th) < 1e-4
        ths = ca.if_else(small, 1.0, th)
        a = ca.if_else(small, 1.0 - th * th / 6.0, ca.sin(ths) / ths)
        b = ca.if_else(small, th / 2.0 - th ** 3 / 24.0, 2.0 * ca.sin(ths / 2.0) ** 2 / ths)
        return a, b
    if abs(th) < 1e-4:
        return 1.0 - th * th / 6.0, th / 2.0 - th ** 3 / 24.0
    return math.sin(th) / th, 2.0 * math.sin(th / 2.0) ** 2 / th


def _posture(lib, s, p: Mapping[str, Any], b):
    """(x, y, phi, v, w) at time s after the start of piece ``p`` (NumPy: lib=np; CasADi: ca)."""
    u = lib.fmin(lib.fmax(s / b, 0.0), 1.0)
    dv, dw = p["v_b"] - p["v_a"], p["w_b"] - p["w_a"]
    v = p["v_a"] + dv * _smooth(u)
    w = p["w_a"] + dw * _smooth(u)
    phi = p["phi0"] + p["w_a"] * s + dw * b * _smooth_integral(u)
    # constant part: arc / line / point in closed form
    A, B = _sinc_terms(p["w_a"] * s)
    c0, s0 = lib.cos(p["phi0"]), lib.sin(p["phi0"])
    x_c = p["x0"] + p["v_a"] * s * (c0 * A - s0 * B)
    y_c = p["y0"] + p["v_a"] * s * (s0 * A + c0 * B)
    # blend window: Gauss-Legendre on [0, s]
    x_q, y_q = p["x0"], p["y0"]
    for xi, wq in zip(_XI, _WQ):
        sig = 0.5 * s * (1.0 + float(xi))
        ug = lib.fmin(lib.fmax(sig / b, 0.0), 1.0)
        vg = p["v_a"] + dv * _smooth(ug)
        pg = p["phi0"] + p["w_a"] * sig + dw * b * _smooth_integral(ug)
        x_q = x_q + 0.5 * s * float(wq) * vg * lib.cos(pg)
        y_q = y_q + 0.5 * s * float(wq) * vg * lib.sin(pg)
    if lib is ca:
        x = ca.if_else(p["blend"] > 0.5, x_q, x_c)
        y = ca.if_else(p["blend"] > 0.5, y_q, y_c)
    else:
        x, y = (x_q, y_q) if p["blend"] > 0.5 else (x_c, y_c)
    return x, y, phi, v, w


def _pieces(segments: tuple[Segment, ...], blend: float, heading: float) -> list[dict]:
    nominal = [seg.nominal() for seg in segments]
    pose = (0.0, 0.0, float(heading))
    pieces, t = [], 0.0
    for i, (v, w, T) in enumerate(nominal):
        if i > 0:                              # the blend window into segment i
            v0, w0, _ = nominal[i - 1]
            pieces.append(dict(t0=t - blend / 2.0, v_a=v0, v_b=v, w_a=w0, w_b=w, blend=1.0,
                               dur=blend))
        start = 0.0 if i == 0 else t + blend / 2.0
        end = t + T - blend / 2.0
        pieces.append(dict(t0=start, v_a=v, v_b=v, w_a=w, w_b=w, blend=0.0, dur=end - start))
        t += T
    for p in pieces:                           # chain the start postures
        p["x0"], p["y0"], p["phi0"] = pose
        x, y, phi, _, _ = _posture(np, p["dur"], p, blend)
        pose = (float(x), float(y), float(phi))
    return pieces


def piece_table(segments: tuple[Segment, ...], blend: float, heading: float) -> np.ndarray:
    """The key vector k (order :func:`sequence_key_names`): blend, heading, then N_PIECES pieces
    of PIECE_FIELDS; unused pieces start at t0 = PAD_T0 (never active) with zero speeds."""
    rows = [[p[f] for f in PIECE_FIELDS] for p in _pieces(segments, blend, heading)]
    pad = [PAD_T0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    rows += [pad] * (N_PIECES - len(rows))
    return np.concatenate([[blend, heading], np.asarray(rows, dtype=float).ravel()])


def total_duration(segments: tuple[Segment, ...]) -> float:
    """Sum of the nominal durations (s): when the last segment ends."""
    return float(sum(seg.nominal()[2] for seg in segments))


def end_pose(segments: tuple[Segment, ...], blend: float, heading: float) -> tuple[float, float, float]:
    """(x, y, phi) of the reference when the last segment ends (m, m, rad)."""
    pieces = _pieces(segments, blend, heading)
    last = pieces[-1]
    x, y, phi, _, _ = _posture(np, total_duration(segments) - last["t0"], last, blend)
    return float(x), float(y), float(phi)


def reference_expr(t: ca.SX, k: ca.SX) -> dict[str, ca.SX]:
    """x_d, y_d, phi_d, v_d, omega_d of a sequence at time t with key vector k (SX)."""
    b = k[0]
    n = len(PIECE_FIELDS)
    rows = [k[2 + j * n: 2 + (j + 1) * n] for j in range(N_PIECES)]
    active = rows[0]
    for row in rows[1:]:                       # pieces are in time order; padding never fires
        active = ca.if_else(t >= row[0], row, active)
    p = {f: active[i] for i, f in enumerate(PIECE_FIELDS)}
    x, y, phi, v, w = _posture(ca, t - p["t0"], p, b)
    return {"x_d": x, "y_d": y, "phi_d": phi, "v_d": v, "omega_d": w}
