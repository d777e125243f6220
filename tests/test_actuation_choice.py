"""Issue 20, B1/B2: the controller believes the scenario's actuation unless a mismatch is asked
for, and a vehicle of one's own must say which actuation it has."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

import wipcas
from wipcas.io.config import ConfigError, load_scenario, scenario_to_toml
from wipcas.model.exported import Actuation
from wipcas.model.params import Params

ROOT = Path(__file__).resolve().parent.parent
ME = Params.paper().replace(m_p=2.0, m_c=0.3, m_w=0.05, J_w=4e-5, J_phi=0.01, J_c=1e-3,
                            r=0.04, l=0.12, d=0.2)


def test_scenario_paper_controller_follows_the_scenario_actuation():
    sc = wipcas.Scenario.paper(vehicle=ME, gains="defaults", actuation="body")
    assert sc.actuation is Actuation.BODY and sc.controller.actuation is Actuation.BODY
    assert wipcas.Scenario.paper(actuation="body").controller.actuation is Actuation.BODY
    # a mismatch is asked for by passing the controller
    ctrl = wipcas.Scenario.paper(vehicle=ME, gains="defaults", actuation="wheel").controller
    mis = wipcas.Scenario.paper(vehicle=ME, actuation="body", controller=ctrl)
    assert mis.actuation is Actuation.BODY and mis.controller.actuation is Actuation.WHEEL


def test_tuned_gains_are_the_same_from_python_and_from_a_file(tmp_path):
    """The new user's robot: Scenario.paper(..., gains="tune", actuation="body") and the same
    robot loaded from a file give the same gains (they differed: c 5.74 vs 5.39)."""
    py = wipcas.Scenario.paper(vehicle=ME, gains="tune", actuation="body")
    base = wipcas.Scenario.paper(vehicle=ME, gains="defaults", actuation="body")
    f = tmp_path / "me.toml"
    f.write_text(scenario_to_toml(base))
    from wipcas.design import tune
    from_file = load_scenario(f, require_gains=False)
    d = tune.design_for(from_file, variant="corrected")
    assert from_file.controller.actuation is Actuation.BODY
    assert py.controller.gains == d.gains


def test_scenario_paper_needs_the_actuation_of_another_vehicle():
    with pytest.raises(ValueError, match=r'actuation="wheel".*actuation="body"'):
        wipcas.Scenario.paper(vehicle=ME, gains="defaults")
    assert wipcas.Scenario.paper().actuation is Actuation.WHEEL       # the paper's vehicle: as printed


def _file(tmp_path, actuation_line):
    text = scenario_to_toml(wipcas.Scenario.paper(vehicle=ME, gains="defaults", actuation="wheel"))
    text = text.replace('actuation = "wheel"\n', "", 1) if actuation_line is None else text
    f = tmp_path / "robot.toml"
    f.write_text(text)
    return f


def test_a_file_without_actuation_for_another_vehicle_is_a_config_error(tmp_path):
    f = _file(tmp_path, None)
    assert '[vehicle]' in f.read_text() and f.read_text().count("actuation") == 1  # only [controller]'s
    with pytest.raises(ConfigError, match=r"\[vehicle\]\.actuation.*\"wheel\".*\"body\""):
        load_scenario(f)
    r = subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(f), "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "[vehicle].actuation" in r.stderr and '"body"' in r.stderr


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "vehicles").glob("*.toml")))
def test_every_shipped_vehicle_states_its_actuation(path):
    import tomllib
    data = tomllib.loads(path.read_text())
    assert data["vehicle"].get("actuation") in ("wheel", "body"), path.name


@pytest.mark.slow
def test_sim_and_tune_print_the_assumed_actuation(tmp_path):
    r = subprocess.run([sys.executable, "-m", "wipcas", "tune", "--config",
                        str(ROOT / "scenarios" / "vehicles" / "desktop.toml"), "--out",
                        str(tmp_path / "t.toml")], capture_output=True, text=True, timeout=600)
    assert "actuation: the vehicle's is body, the controller assumes body" in r.stdout, r.stdout
    sc = dataclasses.replace(load_scenario(ROOT / "scenarios" / "line_rk.toml"))
    cfg = tmp_path / "short.toml"
    cfg.write_text(scenario_to_toml(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.5))))
    r = subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg), "--out",
                        str(tmp_path / "run"), "--format", "none"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode in (0, 5), r.stderr
    assert r.stdout.strip().count("\n") == 0
    assert "actuation wheel, controller assumes wheel" in r.stdout
