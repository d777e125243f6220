"""[vehicle] actuation, [controller] torque_limit / actuation, [noise] and [push]: parsing,
errors that name the key, and the TOML round trip."""
from __future__ import annotations

import math

import pytest

from wipcas.io.config import ConfigError, load_scenario, scenario_to_toml
from wipcas.model.exported import Actuation
from wipcas.sim.scenario import Noise, Push

BASE = """
[vehicle]
preset = "paper"
{vehicle}
[controller]
{controller}
[trajectory]
kind = "circle"
radius = 2.0
omega = 0.5
[sim]
{sim}
{extra}
"""


def write(tmp_path, **parts):
    p = tmp_path / "cfg.toml"
    p.write_text(BASE.format(**{k: parts.get(k, "") for k in ("vehicle", "controller", "sim", "extra")}))
    return p


def error(tmp_path, **parts) -> str:
    p = write(tmp_path, **parts)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    assert str(p) in str(ei.value)
    return str(ei.value)


def test_defaults(tmp_path):
    sc = load_scenario(write(tmp_path))
    assert sc.actuation is Actuation.WHEEL and sc.controller.actuation is Actuation.WHEEL
    assert math.isinf(sc.controller.torque_limit)
    assert sc.noise == Noise() and not sc.noise.active
    assert sc.push is None


def test_full_round_trip(tmp_path):
    sc = load_scenario(write(
        tmp_path, controller="torque_limit = 30.0",
        extra="[noise]\ntheta = 0.002\ntheta_dot = 0.01\nseed = 7\nrate_hz = 50.0\n"
              "[push]\nt = 2.5\ntheta_dot = -0.4\n"))
    assert sc.controller.torque_limit == 30.0
    assert sc.noise.theta == 0.002 and sc.noise.theta_dot == 0.01 and sc.noise.seed == 7
    assert sc.noise.rate_hz == 50.0 and sc.noise.std[3] == 0.002 and sc.noise.active
    assert sc.push == Push(t=2.5, theta_dot=-0.4)
    p = tmp_path / "resolved.toml"
    p.write_text(scenario_to_toml(sc))
    assert load_scenario(p) == sc


def test_controller_actuation_follows_vehicle(tmp_path):
    # the body-mounted model may not be generated in this checkout: then a clear error
    try:
        sc = load_scenario(write(tmp_path, vehicle='actuation = "body"'))
    except ConfigError as err:
        pytest.fail(f"parsing alone must not need the body model: {err}")
    assert sc.actuation is Actuation.BODY and sc.controller.actuation is Actuation.BODY


@pytest.mark.parametrize("parts, key, text", [
    ({"vehicle": 'actuation = "hub"'}, "[vehicle].actuation", "wheel"),
    ({"controller": 'actuation = 3'}, "[controller].actuation", "body"),
    ({"controller": "torque_limit = -1.0"}, "[controller].torque_limit", "> 0"),
    ({"controller": "torque_limit = true"}, "[controller].torque_limit", "number"),
    ({"extra": "[noise]\ntheta = -0.1"}, "[noise].theta", ">= 0"),
    ({"extra": "[noise]\ntheta = nan"}, "[noise].theta", "nan"),
    ({"extra": "[noise]\nseed = 1.5"}, "[noise].seed", "integer"),
    ({"extra": "[noise]\nrate_hz = 0"}, "[noise].rate_hz", "> 0"),
    ({"extra": "[noise]\nbogus = 1"}, "[noise].bogus", "allowed keys"),
    ({"extra": "[push]\nt = 1.0"}, "[push].theta_dot", "required"),
    ({"extra": "[push]\nt = 1.0\ntheta_dot = 0.1\nx = 1"}, "[push].x", "allowed keys"),
    ({"extra": "[push]\nt = 1.005\ntheta_dot = 0.1"}, "push.t", "output grid"),
    ({"extra": "[push]\nt = 25.0\ntheta_dot = 0.1"}, "push.t", "t_end"),
    ({"sim": 'integrator = "rk"\nrk_step = 0.01', "extra": "[noise]\ntheta = 0.1\nrate_hz = 1000.0"},
     "noise.rate_hz", "rk_step"),
])
def test_errors_name_the_key(tmp_path, parts, key, text):
    msg = error(tmp_path, **parts)
    assert key in msg and text in msg, msg
