"""Issue 20, B3: the unit slips of a new user's robot are caught, with the likely cause."""
import subprocess
import sys
import warnings

import pytest

import wipcas
from wipcas.io.config import ConfigError, load_scenario, scenario_to_toml
from wipcas.model import plausibility as pl
from wipcas.model.params import Params

# the new user's robot: 2.4 kg, body motors, in SI units
ME = Params.paper().replace(m_p=2.0, m_c=0.3, m_w=0.05, J_w=4e-5, J_phi=0.01, J_c=1e-3,
                            r=0.04, l=0.12, d=0.2)


def test_a_consistent_robot_has_no_warnings():
    assert pl.check_plausible(ME) == []
    assert pl.implied_J_v(ME) > 0


@pytest.mark.parametrize("field, value, cause", [
    ("r", 40.0, "millimetres"), ("l", 120.0, "millimetres"), ("d", 200.0, "millimetres"),
    ("m_p", 2000.0, "grams"), ("m_w", 50.0 * 1000 / 1000 * 20, "grams"),
])
def test_unit_slips_name_the_field_and_the_likely_cause(field, value, cause):
    p = ME.replace(**{field: value})
    msgs = pl.unit_slips(p)
    assert msgs and msgs[0].startswith(f"{field} = {value:g}") and cause in msgs[0]
    assert f"did you mean {field} = {value / 1000:g}?" in msgs[0]
    with pytest.raises(pl.ImplausibleUnits, match=field):
        pl.check_units(p)
    with pytest.raises(ValueError, match=cause):
        wipcas.Scenario.paper(vehicle=p, gains="defaults", actuation="body")


def test_J_phi_implying_a_negative_J_v_is_a_warning_naming_it():
    p = ME.replace(J_phi=1e-4)
    msgs = pl.check_plausible(p)
    assert any(m.startswith("J_phi = 0.0001") and "J_v = " in m and "< 0" in m for m in msgs), msgs
    with pytest.warns(pl.PlausibilityWarning, match="J_v"):
        wipcas.Scenario.paper(vehicle=p, gains="defaults", actuation="body")
    assert any("J_w" in m for m in pl.check_plausible(ME.replace(J_w=1.0)))


def test_the_paper_vehicle_is_not_flagged_by_the_loaders():
    with warnings.catch_warnings():
        warnings.simplefilter("error", pl.PlausibilityWarning)
        wipcas.Scenario.paper()
        load_scenario("paper")
    # its printed numbers are implausible, and the report says so; the checker says so too
    assert len(pl.check_plausible(Params.paper())) == 2


def _robot_file(tmp_path, **change):
    sc = wipcas.Scenario.paper(vehicle=ME, gains="defaults", actuation="body")
    text = scenario_to_toml(sc)
    for k, v in change.items():
        old = f"{k} = {getattr(ME, k)!r}"
        assert old in text, old
        text = text.replace(old, f"{k} = {v!r}", 1)
    f = tmp_path / "robot.toml"
    f.write_text(text)
    return f


def test_a_file_with_millimetres_is_a_config_error_and_exit_2(tmp_path):
    f = _robot_file(tmp_path, r=40.0)
    with pytest.raises(ConfigError, match=r"\[vehicle\]\.r = 40 m.*millimetres.*r = 0.04"):
        load_scenario(f)
    r = subprocess.run([sys.executable, "-m", "wipcas", "tune", "--config", str(f), "--out",
                        str(tmp_path / "t.toml")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "millimetres" in r.stderr


def test_a_file_with_a_negative_J_v_loads_with_a_warning(tmp_path):
    f = _robot_file(tmp_path, J_phi=1e-4)
    with pytest.warns(pl.PlausibilityWarning, match=r"\[vehicle\]\.J_phi = 0.0001"):
        load_scenario(f)


def test_extreme_values_do_not_break_the_checks():
    for k in ("r", "d", "m_w", "J_w", "J_phi"):
        for v in (1e308, 1e-308):
            pl.check_plausible(ME.replace(**{k: v}))          # no OverflowError / ZeroDivisionError
