"""The sensor error streams and the sampling rules of the sensor loop (issue 16,
``[sensors]``; :mod:`wipcas.model.sensors`, docs/sensors-in-the-loop.md).

Everything random is drawn up front, before the run, so the Python loop and the C driver
(``wip_sil.c``) get the same arrays and a run is reproducible bit for bit:

``rng = numpy.random.Generator(numpy.random.PCG64(sensors.seed))``, then, with
``n_imu = n // imu_per + 1`` IMU samples (n loop samples, ``imu_per`` loop samples per IMU
sample), in this order:

1. ``zg = rng.standard_normal((n_imu, 3))``  gyro white noise
2. ``za = rng.standard_normal((n_imu, 3))``  accelerometer white noise
3. ``zw = rng.standard_normal((n_imu, 3))``  gyro bias random-walk increments

(each row j is IMU sample j, columns x, y, z; all three are drawn even when a standard
deviation is 0, so the streams of one seed do not depend on which errors are on).  With
``T = imu_per * dt`` and ``walk_0 = 0``, ``walk_j = walk_{j-1} + gyro_bias_walk sqrt(T)
zw_{j-1}``::

    gyro_err[j]  = gyro_bias  + walk_j + gyro_std  * zg[j]
    accel_err[j] = accel_bias          + accel_std * za[j]

IMU sample j (at loop sample k = j * imu_per) reads ``clip(true + err[j], -range,
range)``; encoders read ``floor(angle * cpr / (2 pi))`` (int64) every ``enc_per``
samples.  Both are held in between.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wipcas.model.sensors import Sensors

__all__ = ["SensorStreams", "streams", "period_samples", "imu_reading", "encoder_counts"]


def period_samples(rate_hz: float, dt: float) -> int:
    """Loop samples per sensor sample (1 / (rate dt), a whole number by validation)."""
    return max(1, int(round(1.0 / (rate_hz * dt))))


@dataclass(frozen=True)
class SensorStreams:
    """A run's drawn sensor errors (module docstring): ``gyro_err``, ``accel_err`` of shape
    (n_imu, 3), float64, C-contiguous; the sampling periods in loop samples; the ranges."""

    imu_per: int
    enc_per: int
    gyro_err: np.ndarray
    accel_err: np.ndarray
    gyro_range: float
    accel_range: float
    cpr: int


def streams(sensors: Sensors, n: int, dt: float) -> SensorStreams:
    """The error streams of a run of ``n`` loop samples (k = 0..n) of period ``dt``."""
    imu_per = period_samples(sensors.imu_rate_hz, dt)
    enc_per = period_samples(sensors.encoder_rate_hz, dt)
    n_imu = n // imu_per + 1
    rng = np.random.Generator(np.random.PCG64(sensors.seed))
    zg = rng.standard_normal((n_imu, 3))
    za = rng.standard_normal((n_imu, 3))
    zw = rng.standard_normal((n_imu, 3))
    walk = np.zeros((n_imu, 3))
    if n_imu > 1:
        walk[1:] = np.cumsum(sensors.gyro_bias_walk * math.sqrt(imu_per * dt) * zw[:-1], axis=0)
    gyro = np.asarray(sensors.gyro_bias) + walk + sensors.gyro_std * zg
    accel = np.asarray(sensors.accel_bias) + sensors.accel_std * za
    return SensorStreams(imu_per, enc_per, np.ascontiguousarray(gyro),
                         np.ascontiguousarray(accel), sensors.gyro_range, sensors.accel_range,
                         sensors.encoder_cpr)


def imu_reading(s: SensorStreams, j: int, gyro_true, accel_true) -> tuple[np.ndarray, np.ndarray]:
    """IMU sample j: the true readings plus the drawn errors, clipped to the full scales."""
    g = np.clip(np.asarray(gyro_true, dtype=float).ravel() + s.gyro_err[j],
                -s.gyro_range, s.gyro_range)
    a = np.clip(np.asarray(accel_true, dtype=float).ravel() + s.accel_err[j],
                -s.accel_range, s.accel_range)
    return g, a


def encoder_counts(angles, cpr: int) -> np.ndarray:
    """Counts [left, right] of the encoder angles (rad): floor(angle cpr / (2 pi)), int64."""
    return np.floor(np.asarray(angles, dtype=float) * cpr / (2 * math.pi)).astype(np.int64)
