"""The firmware's sensor path (issue 16): what ``wip_step_sensors`` needs beyond ``wip_step``.

A scenario with ``[sensors]`` and ``[estimator]`` gets a firmware whose
``wip_step_sensors(ctx, s, ref, duty)`` takes the raw IMU sample, the encoder counters and
the battery voltage (``wip_sensors``) instead of the state.  This module is the one place
that says, for such a scenario (a :class:`SensorSpec`):

* which generated C it needs: the estimator of :mod:`wipcas.control.estimator`
  (``wip_estimator_<kind>[_body]`` and its ``_init``, file ``wip_estimator[_f32].c``) and,
  with ``[motors]``, the inverse motor model ``wip_motor_duty`` of
  :func:`wipcas.model.motors.functions` (file ``wip_motor[_f32].c``), both precisions;
* the fields ``wip_config.sens[]`` adds after ``c`` (:func:`sensor_fields`, with ranges,
  named like every other field by ``wip_config_field_name``) and their values for the
  scenario (:func:`sensor_values`);
* the macros of ``wip_controller_dims.h`` that wire them into ``wip_firmware.c``
  (:func:`dims_defines`): which entry of the estimator's ``q`` and the motor vector ``mp``
  comes from which config field, so the hand-written C never hard-codes an order.

Field order of ``sens[]``: ``gyro_range`` (rad/s), ``accel_range`` (m/s^2),
``encoder_cpr`` (counts per wheel revolution), then the estimator kind's own parameters
(``estimator.<name>``: every entry of its ``q`` that is not dt, cpr, r or d, which come
from ``dt``, ``encoder_cpr`` and the nominal ``r``, ``d`` of ``c``), then with motors
``motors.R, motors.k_t, motors.N, motors.eta, motors.i_max, motors.b, motors.tau_c,
motors.w_c`` (the controller's nominal motor; the battery voltage is *measured*, not
configured) and ``v_bat_min`` (V, the brown-out threshold below which the firmware
refuses to compute a duty: :data:`V_BAT_MIN_FRACTION` of the nominal ``V_bat``, a choice
of ``wipcas codegen`` that a user may change in ``wip_config_<name>.c``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from wipcas.cgen.fields import Field
from wipcas.control import estimator as est
from wipcas.model import motors
from wipcas.model.exported import Actuation
from wipcas.model.params import PARAM_NAMES

__all__ = ["SensorSpec", "spec_of", "sensor_fields", "sensor_values", "functions",
           "dims_defines", "V_BAT_MIN_FRACTION", "DEAD_ACCEL_FRACTION", "nominal_motor"]

#: v_bat_min = this fraction of the nominal battery voltage (``wipcas codegen``'s value)
V_BAT_MIN_FRACTION = 0.5
#: a dead IMU: |accel| below this fraction of the nominal g, or an all-zero sample
DEAD_ACCEL_FRACTION = 0.2

#: the entries of an estimator's q the firmware fills from other config fields
_SHARED_Q = {"dt": "(cfg)->dt", "cpr": "(cfg)->sens[WIP_SENS_CPR]",
             "r": f"(cfg)->c[{PARAM_NAMES.index('r')}]", "d": f"(cfg)->c[{PARAM_NAMES.index('d')}]"}
#: ranges of an estimator kind's own parameters (name in q -> (lo, hi, unit)); a parameter
#: without an entry ranges over _EST_DEFAULT_RANGE
EST_PARAM_RANGE = {"f_c": (1e-3, 100.0, "Hz"),
                   # the EKF's bias random-walk variance: 0 is a constant bias
                   "bias_walk": (0.0, 1e12, "rad^2/s^3")}
_EST_DEFAULT_RANGE = (1e-12, 1e12, "(estimator parameter)")
#: the configured motor fields (MOTOR_PARAM_NAMES without the measured V_bat)
MOTOR_FIELDS = tuple(n for n in motors.MOTOR_PARAM_NAMES if n != "V_bat")
_MOTOR_RANGE = {"R": (1e-4, 1e3, "ohm"), "k_t": (1e-6, 1e2, "N*m/A"), "N": (1.0, 1e5, "(ratio)"),
                "eta": (1e-2, 1.0, "(efficiency)"), "i_max": (1e-3, 1e4, "A"),
                "b": (0.0, 1e3, "N*m*s/rad"), "tau_c": (0.0, 1e3, "N*m"),
                "w_c": (1e-4, 1e4, "rad/s")}
assert set(_MOTOR_RANGE) == set(MOTOR_FIELDS)


@dataclass(frozen=True)
class SensorSpec:
    """What the sensor firmware's C depends on: the estimator kind, the *believed*
    actuation (the controller's: it decides the odometry) and whether a motor model turns
    the torques into duties.  Values (ranges, noise, constants) are not part of it."""

    kind: est.EstimatorKind
    actuation: Actuation
    with_motors: bool

    @property
    def q_names(self) -> tuple[str, ...]:
        """The names of the estimator's parameter vector q, in order (its kind's)."""
        return est.param_names(self.kind)

    @property
    def own_q(self) -> tuple[str, ...]:
        """The kind's parameters that are config fields of their own (``estimator.<name>``)."""
        return tuple(n for n in self.q_names if n not in _SHARED_Q)


def nominal_motor(scenario) -> motors.MotorParams:
    """The motor the controller's inverse model believes (``Scenario.believed_motors``:
    ``[controller.motors]`` if given, else the true ``[motors]``)."""
    m = scenario.believed_motors
    if m is None:
        raise ValueError(f"scenario {scenario.name!r} has no [motors]")
    return m


def spec_of(scenario) -> SensorSpec | None:
    """The scenario's :class:`SensorSpec`, or None without ``[sensors]``."""
    if scenario.sensors is None:
        return None
    e = scenario.estimator
    if e is None:
        raise ValueError(f"scenario {scenario.name!r}: [sensors] needs an [estimator]")
    return SensorSpec(est.EstimatorKind.parse(e.kind, "estimator.kind"),
                      Actuation.parse(scenario.controller.actuation, "controller.actuation"),
                      scenario.motors is not None)


def sensor_fields(spec: SensorSpec | None):
    """The fields of ``wip_config.sens[]`` (see the module docstring), as
    :class:`wipcas.cgen.config.Field`; () without sensors."""
    if spec is None:
        return ()
    out = [Field("gyro_range", 1e-2, 1e4, "rad/s"), Field("accel_range", 1.0, 1e4, "m/s^2"),
           Field("encoder_cpr", 4.0, 16777216.0, "counts/rev")]
    for n in spec.own_q:
        lo, hi, unit = EST_PARAM_RANGE.get(n, _EST_DEFAULT_RANGE)
        out.append(Field(f"estimator.{n}", lo, hi, unit))
    if spec.with_motors:
        out += [Field(f"motors.{n}", *_MOTOR_RANGE[n]) for n in MOTOR_FIELDS]
        out.append(Field("v_bat_min", 0.1, 1e3, "V"))
    return tuple(out)


def sensor_values(scenario, spec: SensorSpec | None, dt: float) -> tuple[float, ...]:
    """The values of ``wip_config.sens[]`` for ``scenario`` (field order of
    :func:`sensor_fields`)."""
    if spec is None:
        return ()
    s = scenario.sensors
    q = scenario.estimator_params(dt)
    vals = [float(s.gyro_range), float(s.accel_range), float(s.encoder_cpr)]
    vals += [float(q[spec.q_names.index(n)]) for n in spec.own_q]
    if spec.with_motors:
        m = nominal_motor(scenario)
        vals += [float(getattr(m, n)) for n in MOTOR_FIELDS]
        vals.append(V_BAT_MIN_FRACTION * float(m.V_bat))
    return tuple(vals)


def functions(spec: SensorSpec, suffix: str = "") -> dict:
    """{file stem: [ca.Function, ...]} of the sensor path, C names with ``suffix``."""
    step = est.function(spec.kind, spec.actuation)
    init = est.init_function(spec.kind, spec.actuation)
    out = {"wip_estimator": [_renamed(step, suffix),
                             _renamed(init, suffix)]}
    if spec.with_motors:
        _, duty = motors.functions()
        out["wip_motor"] = [_renamed(duty, suffix)]
    return out


def _renamed(f, suffix: str):
    """``f`` under the name ``f.name() + suffix`` (same graph)."""
    import casadi as ca
    ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return ca.Function(f.name() + suffix, ins, f.call(ins), f.name_in(), f.name_out())


def dims_defines(spec: SensorSpec | None, n_c: int) -> list[tuple[str, str, str]]:
    """(name, value, comment) of the sensor macros of ``wip_controller_dims.h``."""
    if spec is None:
        return [("WIP_HAS_SENSORS", "0", "no [sensors]: wip_step only, no wip_step_sensors"),
                ("WIP_HAS_MOTORS", "0", "no [motors]")]
    flds = sensor_fields(spec)
    names = [f.name for f in flds]
    step = est.function_name(spec.kind, spec.actuation)
    init = est.function_name(spec.kind, spec.actuation, init=True)
    nz = len(est.state_names(spec.kind))
    q_fill = "; ".join(
        f"(q)[{i}] = " + (_SHARED_Q[n] if n in _SHARED_Q
                          else f"(cfg)->sens[{names.index('estimator.' + n)}]")
        for i, n in enumerate(spec.q_names))
    defs = [
        ("WIP_HAS_SENSORS", "1", f"wip_step_sensors: estimator '{spec.kind.value}', "
                                 f"believed actuation {spec.actuation.value}"),
        ("WIP_HAS_MOTORS", "1" if spec.with_motors else "0",
         "duties out (wip_motor_duty)" if spec.with_motors else "torques out (no [motors])"),
        ("WIP_N_SENS", str(len(flds)), "wip_config.sens[]: " + ", ".join(names)),
        ("WIP_SENS_GYRO_RANGE", "0", "sens[] index"), ("WIP_SENS_ACCEL_RANGE", "1", "sens[] index"),
        ("WIP_SENS_CPR", "2", "sens[] index"),
        ("WIP_N_MEAS", str(est.N_MEAS), "meas: [" + ", ".join(est.MEAS_NAMES) + "]"),
        ("WIP_N_Z", str(nz), "z: [" + ", ".join(est.state_names(spec.kind)) + "]"),
        ("WIP_N_Q", str(len(spec.q_names)), "q: [" + ", ".join(spec.q_names) + "]"),
        ("WIP_EST_STEP", step, "estimator step (z, meas, u, q) -> (z_next, y_hat)"),
        ("WIP_EST_INIT", init, "estimator init (meas, pose, q) -> z0"),
        ("WIP_EST_FILL_Q(cfg, q)", "do { " + q_fill + "; } while (0)",
         "q of the estimator from the config"),
        ("WIP_C_G", str(PARAM_NAMES.index("g")), "index of the nominal g in c"),
        *([("WIP_SENS_F_C", str(names.index("estimator.f_c")),
            "sens[] index of the crossover (wip_config_check: f_c * 2 dt < 1)")]
          if "f_c" in spec.own_q else []),
        ("WIP_DEAD_ACCEL_FRACTION", repr(DEAD_ACCEL_FRACTION),
         "dead IMU: |accel| < this * g (or an all-zero sample)"),
    ]
    if spec.with_motors:
        mp_fill = "; ".join(
            f"(mp)[{i}] = " + ("(v_bat)" if n == "V_bat"
                               else f"(cfg)->sens[{names.index('motors.' + n)}]")
            for i, n in enumerate(motors.MOTOR_PARAM_NAMES))
        defs += [("WIP_N_MP", str(len(motors.MOTOR_PARAM_NAMES)),
                  "mp: [" + ", ".join(motors.MOTOR_PARAM_NAMES) + "]"),
                 ("WIP_MP_FILL(cfg, mp, v_bat)", "do { " + mp_fill + "; } while (0)",
                  "mp of wip_motor_duty: the config's motor, the measured v_bat"),
                 ("WIP_SENS_V_BAT_MIN", str(names.index("v_bat_min")), "sens[] index")]
    return defs


def check_crossover(values, spec: SensorSpec | None, dt: float) -> str | None:
    """Why the estimator's crossover is refused at sample time ``dt`` (f_c < 1 / (2 dt)),
    else None."""
    if spec is None or "f_c" not in spec.own_q:
        return None
    fc = values[3 + spec.own_q.index("f_c")]
    if not (isinstance(fc, (int, float)) and math.isfinite(fc) and fc < 0.5 / dt):
        return f"estimator.f_c = {fc!r}: must be below half the sample rate, {0.5 / dt:g} Hz"
    return None
