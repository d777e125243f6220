"""`wipcas compare`: printed, corrected and lqr on one scenario."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wipcas.analysis import compare
from wipcas.io.config import load_scenario, scenario_to_toml
from wipcas.control.controllers import Gains, LqrGains

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compare")
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=4.0))
    cfg = tmp / "short.toml"
    cfg.write_text(scenario_to_toml(sc))
    out = tmp / "cmp"
    r = subprocess.run([sys.executable, "-m", "wipcas", "compare", "--config", str(cfg),
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out, r, sc


@pytest.mark.slow
def test_compare_writes_table_json_and_figure(compared):
    out, r, _ = compared
    for f in ("comparison.md", "comparison.json", "comparison.png", "manifest.json"):
        assert (out / f).is_file(), f
    doc = json.loads((out / "comparison.json").read_text())
    assert list(doc["runs"]) == ["printed", "corrected", "lqr"]
    runs = doc["runs"]
    # the printed law falls on the paper scenario; the other two stay up
    assert runs["printed"]["outcome"] == "fell" and 1.0 < runs["printed"]["t_fall_s"] < 1.3
    assert runs["corrected"]["outcome"] in ("completed", "settled")
    assert runs["lqr"]["outcome"] in ("completed", "settled")
    for v in runs.values():
        assert v["effort_N2m2s"] > 0 and v["peak_torque_Nm"] > 0
        assert set(v["final_errors"]) == {"x_e", "y_e", "phi_e"}
    md = (out / "comparison.md").read_text()
    assert "| printed | fell at" in md and "| lqr |" in md
    assert r.stdout.count("| corrected |") == 1


@pytest.mark.slow
def test_each_variant_gets_its_own_gains_and_the_scenario_rest(compared):
    _, _, sc = compared
    scs = compare.variant_scenarios(sc)
    assert scs["corrected"].controller.gains == sc.controller.gains
    assert scs["printed"].controller.gains == Gains.paper()
    assert scs["lqr"].controller.gains == LqrGains.defaults()
    for s in scs.values():
        assert s.trajectory == sc.trajectory and s.vehicle == sc.vehicle
        assert s.controller.nominal == sc.controller.nominal


def test_effort_is_the_integral_of_the_squared_torques():
    t = np.linspace(0.0, 2.0, 2001)
    # tau_l = 1, tau_r = t: integral of 1 + t^2 over [0, 2] = 2 + 8/3
    assert compare.effort(t, np.ones_like(t), t) == pytest.approx(2 + 8 / 3, rel=1e-6)


@pytest.mark.slow
def test_compare_with_montecarlo_reports_each_variants_success_rate(tmp_path):
    sc = load_scenario(ROOT / "scenarios" / "compare_mc.toml")
    assert sc.montecarlo is not None and sc.montecarlo.n == 40
    text = (ROOT / "scenarios" / "compare_mc.toml").read_text()
    text = text.replace("n = 40", "n = 3").replace("t_end = 20.0", "t_end = 3.0")
    cfg = tmp_path / "mc.toml"
    cfg.write_text(text)
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "wipcas", "compare", "--config", str(cfg),
                        "--out", str(out), "--workers", "1", "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    runs = json.loads((out / "comparison.json").read_text())["runs"]
    for v in ("printed", "corrected", "lqr"):
        mc = runs[v]["mc"]
        assert mc["n"] == 3 and 0.0 <= mc["success_rate"] <= 1.0
        lo, hi = mc["success_ci95"]
        assert lo <= mc["success_rate"] <= hi
    # the printed law falls in every run
    assert runs["printed"]["mc"]["n_settled"] == 0
    assert "MC success rate" in (out / "comparison.md").read_text()


def test_engineering_notation_keeps_small_efforts_visible():
    """Issue 20, B4: 0.0133 and 0.0100 were printed as 0.0 in comparison.md."""
    assert compare.eng(0.0133) == "13.3e-3"
    assert compare.eng(0.0100) == "10.0e-3"
    assert compare.eng(21.63) == "21.6"
    assert compare.eng(1234.5) == "1.23e3"
    assert compare.eng(999.96) == "1.00e3"
    assert compare.eng(-4.2e-7) == "-420e-9"
    assert compare.eng(0.0) == "0" and compare.eng(None) == "-"
    for x in (0.0133, 3.7e-5, 512.0, 7.77e8):
        assert float(compare.eng(x)) == pytest.approx(x, rel=5e-3)


def test_comparison_markdown_prints_small_efforts_in_engineering_notation():
    from wipcas.sim.scenario import Scenario
    sc = Scenario.paper("corrected")
    row = {"outcome": "settled", "t_fall_s": None, "settle_time_s": 1.0, "max_abs_theta_rad": 0.1,
           "peak_torque_Nm": 0.2, "effort_N2m2s": 0.0133,
           "final_errors": {"x_e": 0.0, "y_e": 0.0, "phi_e": 0.0}}
    md = compare.comparison_markdown(sc, {"corrected": row, "lqr": {**row, "effort_N2m2s": 0.0100}})
    assert "| 13.3e-3 |" in md and "| 10.0e-3 |" in md and "| 0.0 |" not in md
