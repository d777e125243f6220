"""wipcas.io.config: every validation error, one by one, and the scenario files."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from wipcas.io.config import USED_GAINS, ConfigError, load_scenario, scenario_to_toml
from wipcas.control.controllers import ControllerVariant, Gains
from wipcas.model.params import Params
from wipcas.sim.scenario import IntegratorKind, Scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

BASE = """
[vehicle]
preset = "paper"
{vehicle}
[controller]
variant = "corrected"
{controller}
{nominal}
[trajectory]
kind = "circle"
radius = 2.0
omega = 0.5
{trajectory}
[initial]
{initial}
[sim]
{sim}
{extra}
"""


def write(tmp_path, name="cfg.toml", **parts):
    text = BASE.format(**{k: parts.get(k, "") for k in
                          ("vehicle", "controller", "nominal", "trajectory", "initial", "sim", "extra")})
    p = tmp_path / name
    p.write_text(text)
    return p


def error(tmp_path, **parts) -> str:
    p = write(tmp_path, **parts)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg, msg           # names the file
    return msg


def test_base_loads(tmp_path):
    sc = load_scenario(write(tmp_path))
    assert sc.vehicle == Params.paper()
    assert sc.name == "cfg"


def test_unknown_section(tmp_path):
    msg = error(tmp_path, extra="[plant]\nm_p = 1.0")
    assert "plant" in msg and "allowed" in msg


@pytest.mark.parametrize("part, section", [
    ("vehicle", "[vehicle]"), ("controller", "[controller]"), ("initial", "[initial]"),
    ("sim", "[sim]"), ("trajectory", "[trajectory]"),
])
def test_unknown_key_in_each_section(tmp_path, part, section):
    msg = error(tmp_path, **{part: "bogus = 1.0"})
    assert f"{section}.bogus" in msg, msg
    assert "1.0" in msg


def test_unknown_key_in_nominal(tmp_path):
    msg = error(tmp_path, nominal="[controller.nominal]\nmodel = \"derived\"")
    assert "[controller.nominal].model" in msg and "m_p" in msg


def test_wrong_type(tmp_path):
    msg = error(tmp_path, vehicle='m_p = "heavy"')
    assert "[vehicle].m_p" in msg and '"heavy"' in msg and "number" in msg


@pytest.mark.parametrize("part, key", [("vehicle", "m_p"), ("controller", "k1"),
                                       ("initial", "theta"), ("sim", "t_end"),
                                       ("trajectory", "radius")])
def test_bool_is_not_a_number(tmp_path, part, key):
    if part == "trajectory":
        p = tmp_path / "t.toml"
        p.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "circle"\n'
                     "radius = true\nomega = 0.5\n")
        with pytest.raises(ConfigError) as ei:
            load_scenario(p)
        msg = str(ei.value)
    else:
        msg = error(tmp_path, **{part: f"{key} = true"})
    assert f".{key}" in msg and "true" in msg.lower(), msg


def test_negative_mass(tmp_path):
    msg = error(tmp_path, vehicle="m_c = -5.0")
    assert "[vehicle].m_c = -5.0" in msg and "> 0" in msg


def test_nan(tmp_path):
    msg = error(tmp_path, controller="c = nan")
    assert "[controller].c = nan" in msg and "finite" in msg


def test_inf_initial(tmp_path):
    msg = error(tmp_path, initial="x_e = inf")
    assert "[initial].x_e" in msg


def test_upright_initial_theta(tmp_path):
    msg = error(tmp_path, initial="theta = 1.6")
    assert "[initial].theta = 1.6" in msg and "pi/2" in msg


@pytest.mark.parametrize("part, line, key, valid", [
    ("controller", 'variant = "fancy"', "[controller].variant", ["printed", "corrected"]),
    ("vehicle", 'model = "exact"', "[vehicle].model", ["derived", "printed"]),
    ("sim", 'integrator = "euler"', "[sim].integrator", ["cvodes", "rk"]),
    ("vehicle", 'preset = "toy"', "[vehicle].preset", ["paper"]),
])
def test_bad_enum_lists_valid_values(tmp_path, part, line, key, valid):
    if part == "controller":  # replace the existing variant line
        p = write(tmp_path)
        p.write_text(p.read_text().replace('variant = "corrected"', line))
        with pytest.raises(ConfigError) as ei:
            load_scenario(p)
        msg = str(ei.value)
    elif key == "[vehicle].preset":
        p = write(tmp_path)
        p.write_text(p.read_text().replace('preset = "paper"', line))
        with pytest.raises(ConfigError) as ei:
            load_scenario(p)
        msg = str(ei.value)
    else:
        msg = error(tmp_path, **{part: line})
    assert key in msg, msg
    for v in valid:
        assert repr(v) in msg, msg


def test_bad_trajectory_key(tmp_path):
    msg = error(tmp_path, trajectory="speed = 1.0")
    assert "[trajectory].speed" in msg and "radius" in msg


def test_bad_trajectory_value(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "circle"\nradius = -1.0\nomega = 0.5\n')
    with pytest.raises(ConfigError, match=r"\[trajectory\]\.radius = -1\.0.*> 0"):
        load_scenario(p)


def test_bad_trajectory_kind(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "spiral"\n')
    with pytest.raises(ConfigError, match=r"\[trajectory\]\.kind = \"spiral\".*'figure8'"):
        load_scenario(p)


def test_missing_vehicle_key_without_preset(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[vehicle]\nm_p = 3.0\n[trajectory]\nkind = "line"\nspeed = 1.0\nheading = 0.0\n')
    with pytest.raises(ConfigError, match=r"\[vehicle\]\.m_c = \(missing\)"):
        load_scenario(p)


def test_max_steps_integer(tmp_path):
    msg = error(tmp_path, sim="max_steps = 10.5")
    assert "[sim].max_steps = 10.5" in msg and "integer" in msg


def test_cross_field_sim(tmp_path):
    msg = error(tmp_path, sim="t_end = 1.0\ndt_out = 2.0")
    assert "[sim].dt_out" in msg


def test_invalid_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[vehicle\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(p)


def test_nominal_mismatch_override(tmp_path):
    sc = load_scenario(write(tmp_path, nominal="[controller.nominal]\nm_p = 3.6\nl = 0.8"))
    assert sc.vehicle.m_p == 3.0 and sc.vehicle.l == 1.0
    assert sc.controller.nominal.m_p == 3.6 and sc.controller.nominal.l == 0.8
    assert sc.controller.nominal.m_c == sc.vehicle.m_c          # others default to the vehicle


def test_nominal_defaults_follow_vehicle_override(tmp_path):
    sc = load_scenario(write(tmp_path, vehicle="m_p = 4.0\nactuation = \"wheel\"", controller='gains = "defaults"'))
    assert sc.vehicle.m_p == 4.0 and sc.controller.nominal.m_p == 4.0


def test_other_vehicle_without_gains_says_run_wipcas_tune(tmp_path):
    p = write(tmp_path, vehicle="m_p = 4.0\nactuation = \"wheel\"", controller="k1 = 6")
    with pytest.raises(ConfigError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert "wipcas tune --config" in msg and str(p) in msg and "not the paper's" in msg
    assert "'c_v'" in msg and "'k1'" not in msg          # names exactly the gains not given
    sc = load_scenario(p, require_gains=False)          # what `wipcas tune` reads
    assert sc.vehicle.m_p == 4.0


def test_other_vehicle_with_every_used_gain_loads(tmp_path):
    gains = Gains.corrected().as_dict()
    given = "\n".join(f"{k} = {gains[k] * 1.5!r}" for k in USED_GAINS[ControllerVariant.CORRECTED])
    sc = load_scenario(write(tmp_path, vehicle="m_p = 4.0\nactuation = \"wheel\"", controller=given))
    assert sc.controller.gains.c == 4.5 and sc.controller.gains.k3 == gains["k3"]   # k3 unused


def test_gains_key_allows_only_defaults(tmp_path):
    with pytest.raises(ConfigError, match=r"\[controller\]\.gains"):
        load_scenario(write(tmp_path, controller='gains = "tuned"'))


def test_gain_override(tmp_path):
    sc = load_scenario(write(tmp_path, controller="k1 = 6"))
    assert sc.controller.gains.k1 == 6.0 and sc.controller.gains.c == 3.0   # corrected default c


def test_paper_toml_is_scenario_paper():
    assert load_scenario(SCENARIOS / "paper.toml") == Scenario.paper("corrected")
    assert load_scenario(SCENARIOS / "paper_printed.toml") == Scenario.paper("printed")


@pytest.mark.parametrize("name", ["paper", "paper_printed", "mismatch", "figure8", "line_rk"])
def test_scenario_files_round_trip(tmp_path, name):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    p = tmp_path / "resolved.toml"
    p.write_text(scenario_to_toml(sc))
    assert load_scenario(p) == sc


def test_scenario_files_content():
    mm = load_scenario(SCENARIOS / "mismatch.toml")
    for k, v in mm.vehicle.as_dict().items():
        if k != "g":
            assert math.isclose(abs(mm.controller.nominal.as_dict()[k] / v - 1), 0.2, rel_tol=1e-9), k
    rk = load_scenario(SCENARIOS / "line_rk.toml")
    assert rk.sim.integrator is IntegratorKind.RK and rk.sim.rk_step == 1e-3
    assert load_scenario(SCENARIOS / "figure8.toml").trajectory.kind.value == "figure8"
