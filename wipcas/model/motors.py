"""DC motor per wheel, with gearbox, battery and driver limits (issue 16, ``[motors]``).

Quasi-static armature model of one motor and its gearbox, all at the wheel side
(``rate`` is the wheel's rate relative to the motor's stator: the wheel rate for
wheel-mounted motors, theta_i' - theta' for body-mounted ones, i.e. ``wip_encoders``):

    V     = clip(duty, -1, 1) V_bat                      terminal voltage, V
    i     = clip((V - k_e N rate) / R, -i_max, i_max)     armature current, A (k_e = k_t)
    tau   = eta N k_t i - b rate - tau_c tanh(rate / w_c) torque on the wheel, N*m

The inductance L (electrical time constant L/R) does not enter this quasi-static torque:
a scenario that gives it is warned with the lag's size against the 1 ms sample
(:func:`lag_warning`); an electrical-lag model is not built.  The
Coulomb friction is smoothed by tanh with the stated rate w_c (so the graph stays
differentiable); eta scales the gearbox output torque in both directions.

:func:`duty_for` inverts it: the friction is fed forward, the current needed for the
commanded torque is clipped to +-i_max, the back-EMF is fed forward, and the duty is
clipped to +-1; so at speed the available voltage, not a constant torque limit, bounds
the torque.  Both functions take SX/MX/DM or floats and the parameter *vector*
(:meth:`MotorParams.as_vector`), so a study may vary every field without rebuilding
a graph; nothing is baked in as a constant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

#: order of :meth:`MotorParams.as_vector` (L is not used by the quasi-static model)
MOTOR_PARAM_NAMES = ("R", "k_t", "N", "eta", "V_bat", "i_max", "b", "tau_c", "w_c")


def lag_warning(m: "MotorParams", dt: float, section: str = "[motors]") -> str | None:
    """The warning for a given inductance, or None without one.  The quasi-static model
    drops the electrical lag: after a duty step the current approaches its new value with
    the time constant L/R, so over the ``dt`` sample in which the step happens the wheel
    loses about (L/R)/dt of that step's torque-time (less when L/R > dt: then the lag
    spans samples, and the closed loop sees a delay the model has not)."""
    if m.L is None:
        return None
    tau = m.L / m.R
    head = (f"{section}.L = {m.L:g} H: not modelled (the motor is quasi-static); its "
            f"electrical time constant L/R = {tau * 1e3:.3g} ms")
    if tau > dt:
        return (head + f" spans {tau / dt:.3g} samples of {dt * 1e3:g} ms: the quasi-static "
                "model does not hold for this motor")
    return (head + f" is {tau / dt:.2g} of the {dt * 1e3:g} ms sample: a duty step loses "
            "about that fraction of its torque within the sample")

@dataclass(frozen=True)
class MotorParams:
    """One wheel's DC motor, gearbox, battery and driver (SI units)."""

    R: float
    """Armature resistance, ohm (> 0)."""
    k_t: float
    """Torque constant, N*m/A, equal to the back-EMF constant k_e in V*s/rad (> 0)."""
    N: float
    """Gear ratio, motor turns per wheel turn (>= 1)."""
    eta: float
    """Gearbox efficiency, in (0, 1]."""
    V_bat: float
    """Battery voltage, V (> 0); the duty cycle is clipped to [-1, 1]."""
    i_max: float
    """Driver current limit, A (> 0)."""
    b: float
    """Viscous friction at the wheel, N*m*s/rad (>= 0)."""
    tau_c: float
    """Coulomb friction at the wheel, N*m (>= 0)."""
    w_c: float
    """Rate at which the Coulomb friction reaches tanh(1) = 76 % of tau_c, rad/s (> 0)."""
    L: float | None = None
    """Armature inductance, H (>= 0), or None: the quasi-static model (no electrical lag)."""

    def __post_init__(self):
        rules = {"R": "> 0", "k_t": "> 0", "N": ">= 1", "eta": "in (0, 1]", "V_bat": "> 0",
                 "i_max": "> 0", "b": ">= 0", "tau_c": ">= 0", "w_c": "> 0"}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "L" and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"motors.{f.name} = {v!r}: must be a finite number")
            rule = rules.get(f.name, ">= 0")
            ok = {"> 0": v > 0, ">= 0": v >= 0, ">= 1": v >= 1, "in (0, 1]": 0 < v <= 1}[rule]
            if not ok:
                raise ValueError(f"motors.{f.name} = {v!r}: must be {rule}")

    def as_vector(self) -> np.ndarray:
        """The motor parameters in MOTOR_PARAM_NAMES order."""
        return np.array([getattr(self, n) for n in MOTOR_PARAM_NAMES], dtype=float)

    @property
    def stall_torque(self) -> float:
        """Wheel torque at duty 1 and rest, N*m (the current limit included)."""
        return self.eta * self.N * self.k_t * min(self.V_bat / self.R, self.i_max)

    @property
    def no_load_rate(self) -> float:
        """Wheel rate at duty 1 without friction or load, rad/s."""
        return self.V_bat / (self.k_t * self.N)


def _unpack(mp):
    if isinstance(mp, MotorParams):
        mp = mp.as_vector()
    if isinstance(mp, np.ndarray):
        mp = ca.DM(mp)
    if mp.numel() != len(MOTOR_PARAM_NAMES):
        raise ValueError(f"motor parameters: {mp.numel()} values; expected "
                         f"{len(MOTOR_PARAM_NAMES)} {list(MOTOR_PARAM_NAMES)}")
    return [mp[i] for i in range(len(MOTOR_PARAM_NAMES))]


def _clip(x, lo, hi):
    return ca.fmin(ca.fmax(x, lo), hi)


def current(duty, rate, mp):
    """Armature current (A) at a duty cycle and wheel rate (relative to the stator)."""
    R, k_t, N, eta, V_bat, i_max, b, tau_c, w_c = _unpack(mp)
    V = _clip(duty, -1, 1) * V_bat
    return _clip((V - k_t * N * rate) / R, -i_max, i_max)


def torque(duty, rate, mp):
    """Wheel torque (N*m) of the motor at ``duty`` (clipped to +-1) and ``rate`` (rad/s,
    wheel relative to stator), with parameter vector or :class:`MotorParams` ``mp``."""
    R, k_t, N, eta, V_bat, i_max, b, tau_c, w_c = _unpack(mp)
    return eta * N * k_t * current(duty, rate, mp) - b * rate - tau_c * ca.tanh(rate / w_c)


def duty_for(tau_cmd, rate, mp):
    """The duty cycle in [-1, 1] that gives ``tau_cmd`` at ``rate`` (inverse of
    :func:`torque`: friction and back-EMF fed forward, current and duty clipped)."""
    R, k_t, N, eta, V_bat, i_max, b, tau_c, w_c = _unpack(mp)
    tau_m = (tau_cmd + b * rate + tau_c * ca.tanh(rate / w_c)) / (eta * N)
    i = _clip(tau_m / k_t, -i_max, i_max)
    return _clip((R * i + k_t * N * rate) / V_bat, -1, 1)


def functions() -> tuple[ca.Function, ca.Function]:
    """``wip_motor_torque(duty, rate, mp)`` and ``wip_motor_duty(tau, rate, mp)`` as CasADi
    Functions of SX (scalar duty/torque and rate, mp[9] in MOTOR_PARAM_NAMES order)."""
    d, w, t = ca.SX.sym("duty"), ca.SX.sym("rate"), ca.SX.sym("tau")
    mp = ca.SX.sym("mp", len(MOTOR_PARAM_NAMES))
    f = ca.Function("wip_motor_torque", [d, w, mp], [torque(d, w, mp)], ["duty", "rate", "mp"], ["tau"])
    g = ca.Function("wip_motor_duty", [t, w, mp], [duty_for(t, w, mp)], ["tau", "rate", "mp"], ["duty"])
    return f, g
