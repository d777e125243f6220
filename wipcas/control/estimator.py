"""State estimators of the sampled-data loop: raw IMU and encoder samples -> the state
estimate the controller is fed (issue 16, ``[estimator]``; docs/estimator.md).

Not in Yue et al. (2015), whose controller (Section 4) is fed the exact state
``y = [x, y, phi, theta, v, omega, theta_dot]``.  A robot measures instead, at each
sample k of period dt:

* ``gyro[3]`` (rad/s) and ``accel[3]`` (m/s^2): ``wip_imu`` in the body frame b (x_b
  forward, y_b = the axle to the left, z_b along the pendulum axis), plus the sensor
  errors of ``[sensors]``;
* ``dcount[2]``: the encoder counts [left, right] since the previous sample (the firmware
  takes the difference of its int32 counters, wrap-safe, so the estimator never sees a
  large count); ``wip_encoders[_body]`` integrated and quantised to ``cpr`` counts per
  wheel revolution.

The interface every kind implements (one CasADi Function per kind and believed
actuation, generated as C for the firmware by ``wipcas.cgen``; nothing a user may vary
is a constant in the graph)::

    wip_estimator_<kind>[_body](z[nz], meas[8], u[2], q[nq]) -> (z_next[nz], y_hat[7])
    wip_estimator_<kind>_init[_body](meas[8], pose[3], q[nq]) -> z0[nz]

``meas = [gyro_x, gyro_y, gyro_z, accel_x, accel_y, accel_z, dcount_l, dcount_r]``,
``u`` the wheel torques (N*m) commanded at the previous sample (the EKF's prediction
input; the complementary filter ignores it), ``q`` the kind's parameters
(:func:`param_names`), ``pose = [x, y, phi]`` the pose the odometry starts from (the
robot's odometry frame is the ground frame of the reference: a robot defines its
reference in the frame its odometry starts in).  ``y_hat`` is the estimate *after*
the sample's measurement, in the order of ``STATE_NAMES``; it is what the controller
receives.

Kinds
-----
``complementary`` (:func:`complementary_function`): what most balancing robots run.

* tilt: ``theta_hat+ = alpha (theta_hat + dt gyro_y) + (1 - alpha) atan2(-accel_x,
  accel_z)``, ``alpha = tau / (tau + dt)``, ``tau = 1 / (2 pi f_c)``
  (:mod:`wipcas.control.complementary`: below the crossover f_c it follows the
  accelerometer's gravity direction, above it the integrated gyro; a gyro bias b leaves
  the steady tilt error b / (2 pi f_c));
* ``theta_dot_hat = gyro_y``;
* yaw rate from the gyro: wip_imu's gyro is ``phi' (-sin theta, 0, cos theta) +
  theta' (0, 1, 0)``, so ``omega_hat = gyro_z cos(theta_hat) - gyro_x sin(theta_hat)``;
* wheel odometry: the wheel turned ``2 pi dcount / cpr`` over the interval (wheel-mounted
  motors, the paper's actuation); a body-mounted motor's encoder turns with the wheel
  *relative to the body*, so the wheel turned that plus the body's pitch increment
  ``dt gyro_y``.  ``v_hat = r (dtheta_l + dtheta_r) / (2 dt)`` (kinematics:
  ``theta_r' = v / r + phi' d / (2 r)``, ``theta_l' = v / r - phi' d / (2 r)``);
* pose, integrated with the heading at the middle of the interval:
  ``phi+ = phi + dt omega_hat``, ``x+ = x + dt v_hat cos(phi + dt omega_hat / 2)``,
  ``y+ = y + dt v_hat sin(phi + dt omega_hat / 2)``.

State ``z = [x, y, phi, theta_hat]``; parameters ``q = [dt, f_c, cpr, r, d]``
(s, Hz, counts per wheel revolution, m, m); r and d are the controller's nominal
(believed) wheel radius and track.  ``init`` starts the tilt at the accelerometer's
``atan2(-accel_x, accel_z)`` (exact at rest) and the pose at ``pose``.

``ekf`` (:mod:`wipcas.control.ekf`): an extended Kalman filter of the nominal plant and
the derived sensors, with the gyro's bias as three more states and the covariance P in z;
``q`` from :meth:`Ekf.param_vector` (dt, ``[sensors]``, the nominal vehicle).

A new kind is one builder pair and one ``_KINDS`` entry with the same interface.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from wipcas.base.options import Option
from wipcas.base import validation
from wipcas.control import ekf
from wipcas.control.complementary import tilt_from_accel
from wipcas.model.exported import Actuation

__all__ = ["EstimatorKind", "Complementary", "Ekf", "MEAS_NAMES", "N_MEAS", "param_names",
           "complementary_function", "complementary_init_function", "function",
           "init_function", "function_name", "state_names"]

#: the order of ``meas`` (module docstring)
MEAS_NAMES = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
              "dcount_l", "dcount_r")
N_MEAS = len(MEAS_NAMES)

#: complementary: the order of z and q
COMPLEMENTARY_STATE = ("x", "y", "phi", "theta")
COMPLEMENTARY_PARAMS = ("dt", "f_c", "cpr", "r", "d")


class EstimatorKind(Option):
    """``[estimator] kind``."""

    COMPLEMENTARY = "complementary"
    """Complementary filter for theta, gyro yaw rate, wheel odometry (module docstring)."""
    EKF = "ekf"
    """Extended Kalman filter from wip_plant, wip_imu, wip_encoders (:mod:`wipcas.control.ekf`)."""


@dataclass(frozen=True)
class Complementary:
    """``[estimator] kind = "complementary"``: its one tuning parameter."""

    crossover_hz: float
    """Crossover frequency f_c of the tilt filter, Hz (> 0, below half the sample rate):
    below it the tilt follows the accelerometer's gravity direction, above it the
    integrated gyro.  A gyro bias b (rad/s) leaves a steady tilt error b / (2 pi f_c);
    a higher f_c lets more of the vehicle's own acceleration into the tilt.  0.1-2 Hz is
    usual for a balancing robot."""

    def __post_init__(self):
        object.__setattr__(self, "crossover_hz",
                           validation.positive("estimator.crossover_hz", self.crossover_hz))

    kind = EstimatorKind.COMPLEMENTARY

    def param_vector(self, dt: float, cpr: float, r: float, d: float) -> list[float]:
        """q = [dt, f_c, cpr, r, d] (COMPLEMENTARY_PARAMS); f_c must lie below 1 / (2 dt)."""
        if not self.crossover_hz < 0.5 / dt:
            raise ValueError(f"estimator.crossover_hz = {self.crossover_hz:g}: must be below "
                             f"half the sample rate, {0.5 / dt:g} Hz")
        return [float(dt), self.crossover_hz, float(cpr), float(r), float(d)]


@dataclass(frozen=True)
class Ekf:
    """``[estimator] kind = "ekf"``: the filter's own tuning.  The measurement noise comes
    from ``[sensors]`` and the model from the controller's nominal vehicle
    (:meth:`param_vector`); these fields are what the sensor model cannot say."""

    accel_process_std: float
    """Std of the nominal model's error in the forward acceleration v', m/s^2 (> 0): how
    much the believed plant may be off (parameter error, unmodelled friction, the motor
    between commanded and actual torque).  0.1-1 m/s^2 for +-20 % parameters."""
    yaw_process_std: float
    """Std of the model error in the yaw acceleration omega', rad/s^2 (> 0)."""
    pitch_process_std: float
    """Std of the model error in the pitch acceleration theta_dot'', rad/s^2 (> 0); the
    larger, the more the tilt follows the sensors instead of the model."""
    init_tilt_std: float
    """Std of the initial tilt (the accelerometer's, which the vehicle's own acceleration
    disturbs), rad (> 0)."""
    init_speed_std: float
    """Std of the initial forward speed (taken as 0), m/s (> 0)."""
    init_rate_std: float
    """Std of the initial yaw and pitch rates (the gyro's), rad/s (> 0)."""
    gyro_bias_std: float
    """Std of each gyro bias component before any data, rad/s (> 0; a MEMS gyro's turn-on
    bias, typically 0.005-0.05 rad/s)."""

    def __post_init__(self):
        for name in ("accel_process_std", "yaw_process_std", "pitch_process_std",
                     "init_tilt_std", "init_speed_std", "init_rate_std", "gyro_bias_std"):
            object.__setattr__(self, name, validation.positive(f"estimator.{name}",
                                                               getattr(self, name)))

    kind = EstimatorKind.EKF

    def param_vector_for(self, scenario, dt: float) -> list[float]:
        """q for a scenario with ``[sensors]``: :meth:`param_vector` with its sensors and the
        controller's nominal vehicle; ``dt`` the loop's sample period, s."""
        return self.param_vector(dt, scenario.sensors, scenario.controller.nominal)

    def param_vector(self, dt: float, sensors, nominal) -> list[float]:
        """q (EKF_PARAMS) from the sample period ``dt`` (s), ``sensors`` (the
        ``[sensors]`` dataclass: ``imu_height``, ``encoder_cpr``, ``gyro_bias_walk``, the
        noise as ``gyro_noise``/``accel_noise`` (std per sample) or
        ``gyro_noise_density``/``accel_noise_density`` with ``imu_rate_hz``) and the
        controller's nominal :class:`~wipcas.model.params.Params`.  A sensor without noise
        is refused (the filter would trust it absolutely)."""
        dt = validation.positive("estimator dt", dt)
        g_std = ekf.noise_std(sensors, "gyro")
        a_std = ekf.noise_std(sensors, "accel")
        walk = validation.nonnegative("sensors.gyro_bias_walk", sensors.gyro_bias_walk)
        cpr = validation.positive("sensors.encoder_cpr", sensors.encoder_cpr)
        h = validation.real("sensors.imu_height", sensors.imu_height)
        return [dt, h, cpr, g_std ** 2, a_std ** 2, ekf.ENC_VAR_COUNTS, walk ** 2,
                self.accel_process_std ** 2, self.yaw_process_std ** 2,
                self.pitch_process_std ** 2, self.init_tilt_std ** 2,
                self.init_speed_std ** 2, self.init_rate_std ** 2, self.gyro_bias_std ** 2,
                *[float(v) for v in nominal.as_vector()]]


def param_names(kind) -> tuple[str, ...]:
    """The names of q for ``kind``, in order."""
    return _KINDS[EstimatorKind.parse(kind, "estimator.kind")][2]


def state_names(kind) -> tuple[str, ...]:
    """The names of z for ``kind``, in order."""
    return _KINDS[EstimatorKind.parse(kind, "estimator.kind")][3]


def function_name(kind, actuation, init: bool = False) -> str:
    """``wip_estimator_<kind>[_init][_body]``."""
    kind = EstimatorKind.parse(kind, "estimator.kind")
    act = Actuation.parse(actuation, "controller.actuation")
    return (f"wip_estimator_{kind.value}" + ("_init" if init else "")
            + ("_body" if act is Actuation.BODY else ""))


def _wheel_increments(meas, q, actuation):
    """The wheels' turns [left, right] over the interval (rad)."""
    dt, cpr = q[0], q[2]
    turn = 2 * math.pi / cpr
    dl, dr = turn * meas[6], turn * meas[7]
    if actuation is Actuation.BODY:                 # the stator pitches with the body
        dl, dr = dl + dt * meas[1], dr + dt * meas[1]
    return dl, dr


def complementary_function(actuation="wheel") -> ca.Function:
    """``wip_estimator_complementary[_body](z[4], meas[8], u[2], q[5]) -> (z_next[4],
    y_hat[7])`` (module docstring)."""
    act = Actuation.parse(actuation, "controller.actuation")
    z = ca.SX.sym("z", len(COMPLEMENTARY_STATE))
    meas = ca.SX.sym("meas", N_MEAS)
    u = ca.SX.sym("u", 2)
    q = ca.SX.sym("q", len(COMPLEMENTARY_PARAMS))
    dt, fc, r = q[0], q[1], q[3]
    gyro, accel = meas[0:3], meas[3:6]
    tau = 1 / (2 * math.pi * fc)
    alpha = tau / (tau + dt)
    theta = alpha * (z[3] + dt * gyro[1]) + (1 - alpha) * tilt_from_accel(accel)
    theta_dot = gyro[1]
    omega = gyro[2] * ca.cos(theta) - gyro[0] * ca.sin(theta)
    dl, dr = _wheel_increments(meas, q, act)
    v = r * (dl + dr) / (2 * dt)
    heading = z[2] + dt * omega / 2
    x = z[0] + dt * v * ca.cos(heading)
    y = z[1] + dt * v * ca.sin(heading)
    phi = z[2] + dt * omega
    z_next = ca.vertcat(x, y, phi, theta)
    y_hat = ca.vertcat(x, y, phi, theta, v, omega, theta_dot)
    # u is part of the interface (the EKF predicts with it); the filter does not use it
    return ca.Function(function_name(EstimatorKind.COMPLEMENTARY, act),
                       [z, meas, u, q], [z_next, y_hat],
                       ["z", "meas", "u", "q"], ["z_next", "y_hat"])


def complementary_init_function(actuation="wheel") -> ca.Function:
    """``wip_estimator_complementary_init[_body](meas[8], pose[3], q[5]) -> z0[4]``: the
    pose given, the tilt from the accelerometer's gravity direction."""
    act = Actuation.parse(actuation, "controller.actuation")
    meas = ca.SX.sym("meas", N_MEAS)
    pose = ca.SX.sym("pose", 3)
    q = ca.SX.sym("q", len(COMPLEMENTARY_PARAMS))
    z0 = ca.vertcat(pose, tilt_from_accel(meas[3:6]))
    return ca.Function(function_name(EstimatorKind.COMPLEMENTARY, act, init=True),
                       [meas, pose, q], [z0], ["meas", "pose", "q"], ["z0"])


#: kind -> (step builder, init builder, q names, z names): one entry per kind
_KINDS = {
    EstimatorKind.COMPLEMENTARY: (complementary_function, complementary_init_function,
                                  COMPLEMENTARY_PARAMS, COMPLEMENTARY_STATE),
    EstimatorKind.EKF: (ekf.ekf_function, ekf.ekf_init_function, ekf.EKF_PARAMS,
                        ekf.EKF_STATE),
}


def function(kind, actuation="wheel") -> ca.Function:
    """The step Function of ``kind`` for the believed ``actuation``."""
    return _KINDS[EstimatorKind.parse(kind, "estimator.kind")][0](actuation)


def init_function(kind, actuation="wheel") -> ca.Function:
    """The init Function of ``kind`` for the believed ``actuation``."""
    return _KINDS[EstimatorKind.parse(kind, "estimator.kind")][1](actuation)
