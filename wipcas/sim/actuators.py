"""The plant between two samples of the sensor loop: wip_plant, the wheel-encoder angles and
the DC motors (issue 16; docs/dev/core.md, "Two closed loops, one plant").

The augmented state ``xa = [x (7), enc_l, enc_r]`` adds the angles (rad) through which the
two encoders have turned since t = 0: the integrals of ``wip_encoders[_body](x, p)`` (the
wheel's spin for wheel-mounted motors, the wheel relative to the body for body-mounted
ones).  The encoders' counts are ``floor(enc * cpr / (2 pi))`` (``wipcas.sim`` sensor
model); the estimator receives their differences.

The input ``u[2]`` held over the sample is, per wheel,

* **ideal torques** (no ``[motors]``): the wheel torques (N*m) themselves;
* **duty cycles** (``[motors]``): the DC motor of :mod:`wipcas.model.motors` turns the
  duty and the encoder rate (the rate of the wheel relative to the motor's stator, so the
  back-EMF is right for both actuations) into the torque, re-evaluated at every stage of
  the step: the torque falls with speed inside the sample as the back-EMF rises.

CasADi functions (nothing a user may vary is a constant; ``mp`` = ``MotorParams.as_vector()``
in ``MOTOR_PARAM_NAMES`` order, ignored by the ideal-torque variant so that every variant
has one signature)::

    wip_sensor_plant[_motor][_body](xa[9], u[2], p[10], mp[9]) -> (xa_dot[9], tau[2], current[2])
    wip_sensor_plant_step[_motor][_body](xa[9], u[2], p[10], mp[9], dt) -> xa_next[9]

The step is one classical RK4 step (``casadi.simpleRK(f, 1, 4)``), as ``wip_plant_step``
(:mod:`wipcas.sim.discrete`); ``current`` is the armature current (A; zeros for ideal
torques).
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca

from wipcas.model import exported as model
from wipcas.model import motors
from wipcas.model.exported import Actuation
from wipcas.model.params import PARAM_NAMES

__all__ = ["N_AUG", "rates_function", "step_function", "function_name"]

#: the length of the augmented state xa
N_AUG = 9
_NP, _NM = len(PARAM_NAMES), len(motors.MOTOR_PARAM_NAMES)


def function_name(base: str, with_motors: bool, actuation) -> str:
    """``<base>[_motor][_body]``."""
    act = Actuation.parse(actuation, "vehicle.actuation")
    return base + ("_motor" if with_motors else "") + ("_body" if act is Actuation.BODY else "")


@lru_cache(maxsize=8)
def rates_function(with_motors: bool, actuation="wheel") -> ca.Function:
    """``wip_sensor_plant[_motor][_body](xa, u, p, mp) -> (xa_dot, tau, current)`` of the
    derived model for the true ``actuation`` (module docstring)."""
    act = Actuation.parse(actuation, "vehicle.actuation")
    xa = ca.SX.sym("xa", N_AUG)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", _NP)
    mp = ca.SX.sym("mp", _NM)
    x = xa[:7]
    rate = model.encoders(act)(x, p)
    if with_motors:
        tau = ca.vertcat(motors.torque(u[0], rate[0], mp), motors.torque(u[1], rate[1], mp))
        cur = ca.vertcat(motors.current(u[0], rate[0], mp), motors.current(u[1], rate[1], mp))
    else:
        tau, cur = u, ca.DM.zeros(2)
    xdot = model.plant("derived", act)(x, tau, p)
    return ca.Function(function_name("wip_sensor_plant", with_motors, act), [xa, u, p, mp],
                       [ca.vertcat(xdot, rate), tau, cur], ["xa", "u", "p", "mp"],
                       ["xa_dot", "tau", "current"])


@lru_cache(maxsize=8)
def step_function(with_motors: bool, actuation="wheel") -> ca.Function:
    """``wip_sensor_plant_step[_motor][_body](xa, u, p, mp, dt) -> xa_next``: one RK4 step
    of :func:`rates_function` with u held (zero-order hold)."""
    act = Actuation.parse(actuation, "vehicle.actuation")
    f = rates_function(with_motors, act)
    xs = ca.SX.sym("xs", N_AUG)
    q = ca.SX.sym("q", 2 + _NP + _NM)               # the held input and the parameters
    rhs = ca.Function("f", [xs, q], [f(xs, q[:2], q[2:2 + _NP], q[2 + _NP:])[0]])
    xa = ca.SX.sym("xa", N_AUG)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", _NP)
    mp = ca.SX.sym("mp", _NM)
    dt = ca.SX.sym("dt")
    nxt = ca.simpleRK(rhs, 1, 4)(xa, ca.vertcat(u, p, mp), dt)
    return ca.Function(function_name("wip_sensor_plant_step", with_motors, act),
                       [xa, u, p, mp, dt], [nxt], ["xa", "u", "p", "mp", "dt"], ["xa_next"])
