"""DC motor per wheel, with gearbox, battery and driver limits (issue 16, ``[motors]``).

Quasi-static armature model of one motor and its gearbox, all at the wheel side
(``rate`` is the wheel's rate relative to the motor's stator: the wheel rate for
wheel-mounted motors, theta_i' - theta' for body-mounted ones, i.e. ``wip_encoders``):

    V     = clip(duty, -1, 1) V_bat                      terminal voltage, V
    i     = clip((V - k_e N rate) / R, -i_max, i_max)     armature current, A (k_e = k_t)
    tau   = eta N k_t i - b rate - tau_c tanh(rate / w_c) torque on the wheel, N*m

**Electrical lag** (optional inductance L, electrical time constant tau_e = L / R): the
armature current follows the terminal voltage with the lag tau_e.  The loop holds the
duty u_k over each sample, so the lag is taken exactly per sample: the lagged duty f (the
terminal voltage over V_bat as the current sees it) relaxes towards c_k = clip(u_k, -1, 1),

    f(t_k + s) = c_k + (f_k - c_k) exp(-s / tau_e),       f_{k+1} = c_k + (f_k - c_k) a,

and the plant sees, held over the sample, its mean ``c_k + (f_k - c_k) b`` with
a = exp(-dt / tau_e), b = (tau_e / dt)(1 - a) (:func:`lag_coefficients`,
:func:`lagged_duty`), in the quasi-static equations above.  This is the RL circuit
``L i' = V - k_e N rate - R i`` with the back-EMF taken at its value, not lagged: the
back-EMF changes on the vehicle's time scale, and the difference is of order
tau_e * d(rate)/dt against the current.  It is exact for any tau_e, also one longer than the
sample (no stiff integration), and L -> 0 gives the quasi-static motor back (L = 0 or no L:
the loop does not apply it at all).  The current limit i_max acts on the lagged current.
The controller's inverse model (:func:`duty_for`) stays quasi-static: a firmware does not
know L.  The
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


def lag_coefficients(m: "MotorParams | None", dt: float) -> tuple[float, float]:
    """(a, b) of the electrical lag over one sample of ``dt`` s (module docstring):
    a = exp(-dt / tau_e), b = (tau_e / dt) (1 - a), tau_e = L / R; (0, 0) without L (or
    L = 0): the quasi-static motor.  Computed once per run, in double, and handed to every
    loop (Python, the compiled twin, the C of the SIL) so that all three use the same
    numbers."""
    if m is None or not m.L:
        return 0.0, 0.0
    tau = m.L / m.R
    a = math.exp(-dt / tau)
    return a, tau / dt * (1.0 - a)


def lagged_duty(u, f, a: float, b: float):
    """One sample of the electrical lag (module docstring) for the held duty ``u`` (any
    value; it is clipped to +-1 as the driver does) and the lagged duty ``f`` at the start
    of the sample: (the duty the plant sees over the sample, its mean; ``f`` at the end).
    With a = b = 0 it returns the clipped duty twice (the quasi-static motor).  NumPy values
    or CasADi expressions (the sampled loop's compiled twin)."""
    symbolic = isinstance(u, (ca.SX, ca.MX)) or isinstance(f, (ca.SX, ca.MX))
    c = _clip(u, -1.0, 1.0) if symbolic else np.minimum(np.maximum(u, -1.0), 1.0)
    return c + (f - c) * b, c + (f - c) * a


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
    """Armature inductance, H (>= 0), or None: the quasi-static model (no electrical lag).
    Given, the true motor's current lags the duty with tau_e = L / R (module docstring);
    in ``[controller.motors]`` it is not used (the inverse model is quasi-static)."""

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
