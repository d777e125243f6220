"""Complementary filter for the tilt theta and its rate theta' (issue 16, ``[estimator]``).

What most balancing robots run.  The gyro's pitch rate (``gyro[1]`` of ``wip_imu``: the
body frame's y axis is the axle) is integrated, which is accurate over short times but
drifts with the gyro's bias; the accelerometer's gravity direction

    theta_acc = atan2(-accel_x, accel_z)          (exact for a body at rest: wip_imu gives
                                                    accel = g (-sin theta, 0, cos theta))

is right on average but disturbed by the vehicle's own accelerations.  The filter
blends them with a crossover frequency f_c (Hz): below f_c it follows the accelerometer,
above it the gyro.  One step of period dt (s), with tau = 1 / (2 pi f_c):

    alpha         = tau / (tau + dt)
    theta_hat+    = alpha (theta_hat + dt gyro_y) + (1 - alpha) theta_acc
    theta_dot_hat = gyro_y

the discrete form of theta_hat' = gyro_y + (theta_acc - theta_hat) / tau.

**Gyro bias.**  The step is linear in gyro_y, so a constant bias b adds to the estimate
the filter's response to b alone, e+ = alpha (e + dt b), whatever the motion is (as long
as theta_acc does not wrap at +-pi).  It settles at e_ss = alpha dt b / (1 - alpha) =
tau b = b / omega_c (omega_c = 2 pi f_c), for any dt: the known steady-state tilt error.
A higher crossover trades it for more of the accelerometer's disturbance.
theta_dot_hat carries b itself.

:func:`complementary_step` is a CasADi Function of SX (dt and f_c are arguments, nothing
is baked in); call order (state, measurement, parameters).
"""
from __future__ import annotations

import math

import casadi as ca

__all__ = ["complementary_step", "steady_state_tilt_error", "tilt_from_accel"]


def tilt_from_accel(accel):
    """theta from the accelerometer's gravity direction, atan2(-a_x, a_z) (rad)."""
    return ca.atan2(-accel[0], accel[2])


def complementary_step() -> ca.Function:
    """``wip_complementary(theta_hat, gyro[3], accel[3], dt, f_c) -> (theta_hat_next,
    theta_dot_hat)``: one step of the filter (module docstring); gyro in rad/s and accel
    in m/s^2 in the body frame of ``wip_imu``, dt in s, f_c in Hz."""
    th = ca.SX.sym("theta_hat")
    gyro, accel = ca.SX.sym("gyro", 3), ca.SX.sym("accel", 3)
    dt, fc = ca.SX.sym("dt"), ca.SX.sym("f_c")
    tau = 1 / (2 * math.pi * fc)
    alpha = tau / (tau + dt)
    nxt = alpha * (th + dt * gyro[1]) + (1 - alpha) * tilt_from_accel(accel)
    return ca.Function("wip_complementary", [th, gyro, accel, dt, fc], [nxt, gyro[1]],
                       ["theta_hat", "gyro", "accel", "dt", "f_c"],
                       ["theta_hat_next", "theta_dot_hat"])


def steady_state_tilt_error(bias: float, f_c: float) -> float:
    """b / omega_c (rad): the tilt error a constant gyro bias b (rad/s) leaves (module docstring)."""
    return bias / (2 * math.pi * f_c)
