"""The firmware's run-time configuration ``wip_config``: its fields, ranges and values.

One list, :func:`fields`, is the source of truth for both sides:

* C: ``wip_controller_dims.h`` gets it as the X-macro ``WIP_CONFIG_FIELDS`` (name,
  lower, upper bound), from which ``wip_firmware.c`` builds the checks of
  ``wip_init`` and ``wip_step``;
* Python: :func:`firmware_config` validates a scenario's values against it before
  ``wipcas codegen`` writes ``wip_config_<name>.c``.

Field order (the ``bad_field`` index of ``wip_init``/``wip_step``): ``dt``,
``tau_max``, ``fall_limit``, ``input_limit``, then the controller parameter vector
``c = Controller.param_vector()``: the nominal parameters (PARAM_NAMES order,
``nominal.m_p`` ...) and the gains (``c``, ``k1``, ...), as ``c[i]`` of the struct.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from wipcas.cgen.fields import Field
from wipcas.model.limits import FALL_ANGLE
from wipcas.model.params import PARAM_NAMES
from wipcas.sim.discrete import DT

__all__ = ["Field", "SCALARS", "FirmwareConfig", "fields", "firmware_config",
           "DT_DEFAULT", "FALL_LIMIT_DEFAULT", "INPUT_LIMIT_DEFAULT"]

#: the firmware's sample time, s: the one definition is wipcas.sim.discrete.DT
DT_DEFAULT = DT
FALL_LIMIT_DEFAULT = FALL_ANGLE          # the fall of wipcas.closedloop
INPUT_LIMIT_DEFAULT = 1e6


#: the four scalar fields of wip_config, in struct order
SCALARS: tuple[Field, ...] = (
    Field("dt", 1e-5, 0.1, "s"),
    Field("tau_max", 1e-3, 1e4, "N*m"),
    Field("fall_limit", 1e-2, FALL_ANGLE, "rad"),
    Field("input_limit", 1.0, 1e7, "(units of y, ref)"),
)

# ranges of the nominal parameters: from a 10 cm desktop robot to a rider on a transporter,
# with margin; the lower bounds also refuse zero and denormal values
_PARAM_RANGE = {
    "m_p": (1e-3, 1e4, "kg"), "m_c": (1e-3, 1e4, "kg"), "m_w": (1e-3, 1e4, "kg"),
    "J_w": (1e-9, 1e4, "kg*m^2"), "J_phi": (1e-9, 1e4, "kg*m^2"), "J_c": (1e-9, 1e4, "kg*m^2"),
    "r": (1e-3, 10.0, "m"), "l": (1e-3, 100.0, "m"), "d": (1e-3, 100.0, "m"),
    "g": (0.1, 100.0, "m/s^2"),
}
assert tuple(_PARAM_RANGE) == PARAM_NAMES
#: the default range of a gain (``FirmwareSupport.gain_range``): every gain of the corrected
#: controller is > 0; this range has decades of margin around the tuned gains of the
#: vehicles in scenarios/vehicles
_GAIN_RANGE = (1e-9, 1e6)


def fields(param_names, gain_range=_GAIN_RANGE, spec=None) -> tuple[Field, ...]:
    """The fields of wip_config for a controller whose c has names ``param_names``; every
    entry of c that is not a nominal parameter ranges over ``gain_range`` (the family's
    ``FirmwareSupport.gain_range``).  ``spec`` (a :class:`wipcas.cgen.sensing.SensorSpec`
    or None): the fields of ``sens[]`` follow c (:func:`wipcas.cgen.sensing.sensor_fields`)."""
    from wipcas.cgen.sensing import sensor_fields      # sensing uses Field (cgen.fields) only
    out = list(SCALARS)
    for name in param_names:
        key = name[len("nominal."):] if name.startswith("nominal.") else None
        lo, hi, unit = (_PARAM_RANGE[key] if key is not None
                        else (float(gain_range[0]), float(gain_range[1]), "(gain)"))
        out.append(Field(name, lo, hi, unit))
    out += sensor_fields(spec)
    return tuple(out)


@dataclass(frozen=True)
class FirmwareConfig:
    """Validated values of wip_config for one scenario (``firmware_config``)."""

    name: str
    dt: float
    tau_max: float
    fall_limit: float
    input_limit: float
    c: tuple[float, ...]
    c_names: tuple[str, ...]
    sens: tuple[float, ...] = ()
    """``wip_config.sens[]`` (sensor, estimator and motor fields; empty without [sensors])"""
    spec: object = None
    """the scenario's :class:`wipcas.cgen.sensing.SensorSpec` (None without [sensors])"""

    def values(self) -> list[float]:
        """The values in ``wip_config`` field order: dt, tau_max, fall_limit, input_limit, then c."""
        return [self.dt, self.tau_max, self.fall_limit, self.input_limit, *self.c, *self.sens]


def firmware_config(scenario, dt: float = DT_DEFAULT, tau_max: float | None = None,
                    fall_limit: float = FALL_LIMIT_DEFAULT,
                    input_limit: float = INPUT_LIMIT_DEFAULT) -> FirmwareConfig:
    """wip_config values of ``scenario``'s controller: c = ``param_vector()``, tau_max =
    ``tau_max`` or else ``[controller] torque_limit`` (which must then be finite).
    ValueError naming every field out of range."""
    from wipcas.sim.discrete import firmware_controller
    ctrl = firmware_controller(scenario)
    if tau_max is None:
        if not math.isfinite(ctrl.torque_limit):
            raise ValueError(f"scenario {scenario.name!r}: the firmware needs a finite torque limit: "
                             "set [controller] torque_limit (N*m per wheel) or pass --tau-max")
        tau_max = ctrl.torque_limit
    from wipcas.cgen import sensing
    spec = sensing.spec_of(scenario)
    sens = sensing.sensor_values(scenario, spec, dt) if spec is not None else ()
    cfg = FirmwareConfig(scenario.name, dt, tau_max, fall_limit, input_limit,
                         tuple(float(v) for v in ctrl.param_vector()), tuple(ctrl.param_names()),
                         sens, spec)
    bad = [r for f, v in zip(fields(cfg.c_names, ctrl.family.firmware.gain_range, spec),
                             cfg.values()) if (r := f.check(v))]
    if (r := sensing.check_crossover(sens, spec, dt)):
        bad.append(r)
    if bad:
        raise ValueError(f"scenario {scenario.name!r}: firmware configuration out of range: "
                         + "; ".join(bad))
    return cfg
