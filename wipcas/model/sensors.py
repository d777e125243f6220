"""The sensor models of the sampled-data loop, ``[sensors]`` (issue 16; docs/sensors.md,
docs/sensors-in-the-loop.md).

Not in Yue et al. (2015), whose controller is fed the exact state.  A :class:`Sensors`
describes the IMU on the pendulum axis (height h above the axle, read by ``wip_imu``)
and the two wheel encoders (``wip_encoders[_body]`` integrated):

* gyro (rad/s, body frame b): ``wip_imu``'s gyro + a constant bias ``gyro_bias`` + a bias
  random walk (``gyro_bias_walk``, rad/s/sqrt(s)) + white noise, clipped to
  +-``gyro_range``;
* accelerometer (m/s^2, specific force in b): ``wip_imu``'s accel + ``accel_bias`` + white
  noise, clipped to +-``accel_range``;
* both sampled at ``imu_rate_hz`` and held between samples;
* encoders: ``floor(angle * encoder_cpr / (2 pi))`` counts (counts per WHEEL revolution =
  motor counts x gear ratio), sampled at ``encoder_rate_hz`` and held.

White noise is given either as a standard deviation per sample (``gyro_noise``,
``accel_noise``) or as a density (``gyro_noise_density`` in rad/s/sqrt(Hz),
``accel_noise_density`` in m/s^2/sqrt(Hz), a datasheet's figure), the per-sample standard
deviation then being density x sqrt(imu_rate_hz) (white noise of that density seen
through a sampler at that rate; an MPU-6050's 0.005 deg/s/sqrt(Hz) = 8.7e-5 rad/s/sqrt(Hz)
at 1 kHz is 2.8e-3 rad/s per sample).  Exactly one of each pair is given.  The error
streams are drawn by :mod:`wipcas.sim.sensing` from ``seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from wipcas.base import validation

__all__ = ["Sensors", "SENSOR_FIELDS", "NOISE_PAIRS"]

#: (std per sample, density) pairs: exactly one of each is given
NOISE_PAIRS = (("gyro_noise", "gyro_noise_density"), ("accel_noise", "accel_noise_density"))
#: the 3-vector fields
VECTOR_FIELDS = ("gyro_bias", "accel_bias")


@dataclass(frozen=True)
class Sensors:
    """``[sensors]``: the IMU and encoder models (module docstring).  Every field is
    required (one of each noise pair, the other None); validated at construction."""

    imu_rate_hz: float
    """IMU sample rate, Hz (its period must be a multiple of the 1 ms loop sample)."""
    imu_height: float
    """h: height of the IMU above the axle along the pendulum axis, m (finite; may be < 0)."""
    gyro_noise: float | None
    """Gyro white noise, standard deviation per sample and axis, rad/s (>= 0), or None."""
    gyro_noise_density: float | None
    """Gyro white-noise density, rad/s/sqrt(Hz) (>= 0), or None."""
    accel_noise: float | None
    """Accelerometer white noise, standard deviation per sample and axis, m/s^2, or None."""
    accel_noise_density: float | None
    """Accelerometer white-noise density, m/s^2/sqrt(Hz), or None."""
    gyro_bias: tuple[float, float, float]
    """Constant gyro bias [x, y, z] in b, rad/s."""
    gyro_bias_walk: float
    """Gyro bias random walk, rad/s/sqrt(s) (>= 0): the bias drifts by a Gaussian of
    standard deviation gyro_bias_walk * sqrt(T) over each IMU period T."""
    accel_bias: tuple[float, float, float]
    """Constant accelerometer bias [x, y, z] in b, m/s^2."""
    gyro_range: float
    """Gyro full scale, rad/s (> 0): readings are clipped to +-gyro_range."""
    accel_range: float
    """Accelerometer full scale, m/s^2 (> 0): readings are clipped to +-accel_range."""
    encoder_cpr: int
    """Encoder counts per WHEEL revolution (motor counts x gear ratio), integer >= 1."""
    encoder_rate_hz: float
    """Encoder sample rate, Hz (its period must be a multiple of the 1 ms loop sample)."""
    seed: int
    """Seed of the sensor error streams (``wipcas.sim.sensing``), 0 <= seed < 2^63."""

    def __post_init__(self):
        s = object.__setattr__
        for name in ("imu_rate_hz", "encoder_rate_hz", "gyro_range", "accel_range"):
            s(self, name, validation.positive(f"sensors.{name}", getattr(self, name)))
        s(self, "imu_height", validation.finite("sensors.imu_height", self.imu_height))
        s(self, "gyro_bias_walk", validation.nonnegative("sensors.gyro_bias_walk",
                                                         self.gyro_bias_walk))
        for std, dens in NOISE_PAIRS:
            a, b = getattr(self, std), getattr(self, dens)
            if (a is None) == (b is None):
                raise ValueError(f"sensors.{std} = {validation.show_value(a)}, sensors.{dens} = "
                                 f"{validation.show_value(b)}: give exactly one of them (std per "
                                 "sample, or the noise density)")
            name = std if a is not None else dens
            s(self, name, validation.nonnegative(f"sensors.{name}", getattr(self, name)))
        for name in VECTOR_FIELDS:
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != 3:
                raise ValueError(f"sensors.{name} = {validation.show_value(v)}: must be 3 "
                                 "numbers [x, y, z] in the body frame")
            s(self, name, tuple(validation.finite(f"sensors.{name}[{i}]", x)
                                for i, x in enumerate(v)))
        s(self, "encoder_cpr", validation.integer("sensors.encoder_cpr", self.encoder_cpr, 1,
                                                  2**31 - 1))
        s(self, "seed", validation.integer("sensors.seed", self.seed, 0, 2**63 - 1))

    @property
    def gyro_std(self) -> float:
        """Gyro noise standard deviation per sample, rad/s."""
        return (self.gyro_noise if self.gyro_noise is not None
                else self.gyro_noise_density * math.sqrt(self.imu_rate_hz))

    @property
    def accel_std(self) -> float:
        """Accelerometer noise standard deviation per sample, m/s^2."""
        return (self.accel_noise if self.accel_noise is not None
                else self.accel_noise_density * math.sqrt(self.imu_rate_hz))

    def as_dict(self) -> dict:
        """The given fields as a TOML-shaped dict (the unused member of each noise pair
        left out; vectors as lists)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


SENSOR_FIELDS = tuple(f.name for f in fields(Sensors))
