"""Vehicle from geometry (issue 16): wipcas.model.geometry and [vehicle.geometry] in TOML."""
from __future__ import annotations

import pytest

import tomllib

from wipcas.io.config import ConfigError, scenario_from_dict
from wipcas.model.geometry import (VehicleGeometry, geometry_warnings, inertias,
                                   params_from_geometry)

#: the small body-motor robot of issue 16 (m_p 2.4 kg, l 0.12 m, r 0.04 m, d 0.18 m)
SMALL = dict(body_mass=2.4, body_depth=0.08, body_width=0.12, body_height=0.25, com_height=0.12,
             axle_mass=0.3, wheel_mass=0.05, wheel_radius=0.04, wheel_width=0.02, track=0.18)


def test_small_robot_inertias_are_the_stated_shapes():
    geo = VehicleGeometry(**SMALL)
    J = inertias(geo)
    assert J["J_w"] == pytest.approx(0.05 * 0.04**2 / 2)
    assert J["I_d"] == pytest.approx(0.05 * (3 * 0.04**2 + 0.02**2) / 12)
    assert J["J_c"] == pytest.approx(2.4 * (0.08**2 + 0.25**2) / 12)
    J_v = 2.4 * (0.08**2 + 0.12**2) / 12 + 0.3 * 0.18**2 / 12 + 2 * J["I_d"]
    assert J["J_v"] == pytest.approx(J_v)
    p = params_from_geometry(geo, 9.81)
    assert (p.m_p, p.m_c, p.m_w, p.r, p.l, p.d, p.g) == (2.4, 0.3, 0.05, 0.04, 0.12, 0.18, 9.81)
    assert p.J_phi == pytest.approx(J_v + (0.05 + J["J_w"] / 0.04**2) * 0.18**2 / 2)
    assert geometry_warnings(geo) == []


def test_inertias_scale_as_mass_times_length_squared():
    geo = VehicleGeometry(**SMALL)
    big = VehicleGeometry(**{k: v * (2.0 if k in ("body_mass", "axle_mass", "wheel_mass") else 3.0)
                             for k, v in SMALL.items()})
    a, b = inertias(geo), inertias(big)
    for k in a:
        assert b[k] == pytest.approx(18.0 * a[k], rel=1e-12), k


def test_a_radius_in_millimetres_is_refused_with_its_likely_cause():
    with pytest.raises(ValueError, match=r"wheel_radius = 40: .*\[0.001, 10\] m.*millimetres: 0.04 m"):
        VehicleGeometry(**{**SMALL, "wheel_radius": 40})


@pytest.mark.parametrize("field, value, match", [
    ("body_mass", 2400.0e3, "reads as grams"),
    ("track", 1e-4, "kilometres"),
    ("com_height", 0.3, "inside the body"),
    ("wheel_width", 0.2, "overlap"),
    ("axle_mass", float("nan"), "finite"),
    ("body_depth", True, "finite number"),
])
def test_impossible_geometry_is_refused_by_field(field, value, match):
    with pytest.raises(ValueError, match=f"geometry.{field} = .*{match}"):
        VehicleGeometry(**{**SMALL, field: value})


def test_suspicious_geometry_warns():
    w = geometry_warnings(VehicleGeometry(**{**SMALL, "wheel_radius": 4.0, "body_height": 5.0}))
    assert any("centimetres" in x for x in w)
    w = geometry_warnings(VehicleGeometry(**{**SMALL, "body_width": 0.2}))
    assert any("body_width" in x for x in w)


TOML = """
[vehicle]
actuation = "body"
g = 9.81
[vehicle.geometry]
{geo}
[controller]
variant = "lqr"
[trajectory]
kind = "line"
speed = 0.2
heading = 0.0
"""


def load_scenario_text(text, source):
    return scenario_from_dict(tomllib.loads(text), source)


def _toml(**over):
    geo = {**SMALL, **over}
    return TOML.format(geo="\n".join(f"{k} = {v!r}" for k, v in geo.items()))


def test_toml_geometry_gives_the_geometry_params():
    sc = load_scenario_text(_toml(), "small.toml")
    assert sc.vehicle == params_from_geometry(VehicleGeometry(**SMALL), 9.81)
    assert sc.actuation.value == "body"


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('actuation = "body"\n', ""), r"\[vehicle\].actuation = \(missing\)"),
    (lambda s: s.replace("g = 9.81\n", "g = 9.81\nJ_c = 0.1\n"), r"\[vehicle\].J_c = 0.1: not allowed"),
    (lambda s: s.replace("wheel_radius = 0.04", "wheel_radius = 40"),
     r"\[vehicle.geometry\].wheel_radius = 40: .*millimetres"),
    (lambda s: s.replace("track = 0.18", "trak = 0.18"), r"\[vehicle.geometry\].trak"),
    (lambda s: s.replace("track = 0.18\n", ""), r"\[vehicle.geometry\].track = \(missing\)"),
])
def test_toml_geometry_errors_name_the_key(edit, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario_text(edit(_toml()), "small.toml")


def test_toml_geometry_warning_names_the_key():
    with pytest.warns(UserWarning, match=r"\[vehicle.geometry\].body_width"):
        try:
            load_scenario_text(_toml(body_width=0.2), "small.toml")
        except ConfigError:
            pass
