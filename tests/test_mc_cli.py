"""`wipcas mc` and `wipcas roa` end to end: outputs, exit codes (0 on success, 2 on bad
input), and the export/replay contract: `wipcas sim` on an exported run reproduces its row."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow          # whole CLI studies in subprocesses (docs/dev/testing.md)

from wipcas.io.tables import read_rows

ROOT = Path(__file__).resolve().parent.parent

MC_SCENARIO = """
name = "mc_short"
[vehicle]
preset = "paper"
[controller]
variant = "corrected"
[trajectory]
kind = "circle"
radius = 2.0
omega = 0.5
[sim]
t_end = 2.0
"""


def wipcas(*args):
    return subprocess.run([sys.executable, "-m", "wipcas", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("mccfg") / "mc_short.toml"
    p.write_text(MC_SCENARIO)
    return p


def test_roa_grid_outputs(config, tmp_path):
    out = tmp_path / "roa"
    r = wipcas("roa", "--config", config, "--theta", "-0.2:0.2:2", "--theta-dot", "0:0.5:2",
               "--out", out, "--workers", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    rows = read_rows(out / "roa.csv")
    assert [(x["run"], x["theta"], x["theta_dot"]) for x in rows] == \
           [(0, -0.2, 0.0), (1, -0.2, 0.5), (2, 0.2, 0.0), (3, 0.2, 0.5)]
    assert all(x["outcome"] in ("settled", "completed", "fell", "diverged") for x in rows)
    assert (out / "roa.png").stat().st_size > 0 and (out / "manifest.json").is_file()
    assert "4 initial states" in r.stdout


@pytest.mark.parametrize("args, match", [
    (["--theta", "0:1", "--theta-dot", "0:0:1"], "--theta = '0:1': must be LO:HI:N"),
    (["--theta", "-2:2:3", "--theta-dot", "0:0:1"], r"--theta = '-2:2:3': \|value\| must stay below"),
    (["--theta", "0:0:1", "--theta-dot", "1:0:3"], "--theta-dot = '1:0:3'"),
])
def test_roa_bad_grid_exits_2(config, tmp_path, args, match):
    r = wipcas("roa", "--config", config, *args, "--out", tmp_path / "x")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert re.search(match, r.stderr), r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, match", [
    (["--n", "0"], "--n = 0: must be an integer >= 1"),
    (["--seed", "-1"], "--seed = -1"),
    (["--scheduler", "nowhere"], "--scheduler = 'nowhere': must be a Dask scheduler address"),
    (["--workers", "0"], "--workers = 0: must be an integer >= 1"),
    (["--export-run", "7", "--n", "3"], "--export-run = 7: must be a run index with 0 <= K < n = 3"),
])
def test_mc_bad_options_exit_2(config, tmp_path, args, match):
    r = wipcas("mc", "--config", config, "--out", tmp_path / "x", *args)
    assert r.returncode == 2, r.stderr
    assert match in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


def test_mc_missing_config_exits_2(tmp_path):
    r = wipcas("mc", "--config", tmp_path / "none.toml", "--out", tmp_path / "x")
    assert r.returncode == 2 and "cannot read the scenario file" in r.stderr


STUDY = MC_SCENARIO + """
[montecarlo]
n = 6
seed = 3
distribution = "normal"
vary = { m_p = 0.2, l = 0.2, J_c = 0.2 }
initial = { theta = [-0.3, 0.3], theta_dot = [-0.5, 0.5] }
sensor_noise = { theta = 0.002, theta_dot = 0.01 }
torque_limit = 20.0
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    cfg = d / "study.toml"
    cfg.write_text(STUDY)
    out = d / "mc"
    r = wipcas("mc", "--config", cfg, "--out", out, "--workers", "2", "--quiet")
    assert r.returncode == 0, r.stderr
    return cfg, out, r


def test_mc_outputs(study):
    cfg, out, r = study
    rows = read_rows(out / "runs.csv")
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert header == ["run", "m_p", "J_c", "l", "theta", "theta_dot", "outcome", "settle_time_s",
                      "t_fall_s", "max_abs_theta", "peak_torque", "final_position_error",
                      "peak_current_A", "max_abs_err_theta", "n_saturated", "n_status"]
    assert [x["run"] for x in rows] == list(range(6))
    # the study's torque limit holds in every run, and binds in some (theta(0) up to 0.3 rad)
    assert all(x["peak_torque"] <= 20.0 for x in rows)
    assert any(x["peak_torque"] == 20.0 for x in rows)
    s = json.loads((out / "summary.json").read_text())
    for k in ("n", "n_settled", "n_fell", "n_diverged", "success_rate", "success_ci95",
              "settle_time_s", "wall_time_s", "runs_per_s", "backend"):
        assert k in s, k
    assert s["n"] == 6 and s["n_settled"] + s["n_completed"] + s["n_fell"] + s["n_diverged"] == 6
    assert set(s["settle_time_s"]) == {"p50", "p90", "max"}
    lo, hi = s["success_ci95"]
    assert lo <= s["success_rate"] <= hi
    assert s["backend"] == "local (2 processes)"
    for f in ("settle_time_hist.png", "outcome_vs_parameters.png", "manifest.json"):
        assert (out / f).stat().st_size > 0
    assert "6 runs:" in r.stdout and "success rate" in r.stdout
    assert r.stderr == ""                      # no progress bar when stderr is not a terminal


def test_mc_is_reproducible_and_n_seed_override(study, tmp_path):
    cfg, out, _ = study
    again = tmp_path / "again"
    r = wipcas("mc", "--config", cfg, "--out", again, "--workers", "1", "--n", "3", "--quiet")
    assert r.returncode == 0, r.stderr
    assert read_rows(again / "runs.csv") == read_rows(out / "runs.csv")[:3]
    other = tmp_path / "other"
    r = wipcas("mc", "--config", cfg, "--out", other, "--workers", "1", "--n", "3", "--seed", "4", "--quiet")
    assert r.returncode == 0, r.stderr
    assert all(a["m_p"] != b["m_p"] for a, b in zip(read_rows(other / "runs.csv"), read_rows(out / "runs.csv")))


@pytest.mark.parametrize("k", [0, 2, 5])
def test_exported_run_replays_its_row(study, tmp_path, k):
    cfg, out, _ = study
    row = read_rows(out / "runs.csv")[k]
    r = wipcas("mc", "--config", cfg, "--export-run", k, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    exported = tmp_path / f"run_{k}.toml"
    text = exported.read_text()
    assert "[montecarlo]" not in text and "torque_limit = 20.0" in text
    sim = wipcas("sim", "--config", exported, "--out", tmp_path / "sim")
    assert "Traceback" not in sim.stderr, sim.stderr
    assert sim.returncode in (0, 3, 4), sim.stderr
    m = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert sim.returncode == {"settled": 0, "completed": 0, "fell": 3, "diverged": 4}[row["outcome"]]
    assert m["outcome"] == row["outcome"]
    assert m["max_abs_theta"] == pytest.approx(row["max_abs_theta"], rel=1e-9)
    assert max(m["peak_torque"].values()) == pytest.approx(row["peak_torque"], rel=1e-9)
    assert (m["settle_time_s"] is None) == (row["settle_time_s"] is None)
    from wipcas.io.config import load_scenario
    sc = load_scenario(exported)
    for name in ("m_p", "J_c", "l"):
        assert getattr(sc.vehicle, name) == row[name]          # exact: floats are written by repr
    assert (sc.initial.theta, sc.initial.theta_dot) == (row["theta"], row["theta_dot"])
    assert sc.noise.theta == 0.002 and sc.noise.seed > 0 and sc.controller.torque_limit == 20.0
    assert sc.controller.nominal == load_scenario(cfg).controller.nominal


@pytest.mark.parametrize("section, match", [
    ("n = 0", "[montecarlo].n = 0: must be an integer >= 1"),
    ("runs = 5", "[montecarlo].runs = 5: unknown key; allowed keys in [montecarlo] are"),
    ('distribution = "cauchy"', "[montecarlo].distribution = \"cauchy\": must be one of ['uniform', 'normal']"),
    ("vary = { mass = 0.1 }", "[montecarlo].vary.mass = 0.1: unknown key"),
    ("vary = { m_p = 1.5 }", "[montecarlo].vary.m_p = 1.5: must be a relative half-width w with 0 < w < 1"),
    ('vary = { m_p = "big" }', "[montecarlo].vary.m_p = \"big\": must be a finite number > 0"),
    ("initial = { theta = 0.3 }", "[montecarlo].initial.theta = 0.3: must be a range [lo, hi]"),
    ("initial = { theta = [0.3, -0.3] }", "lo <= hi"),
    ("sensor_noise = { theta = -0.1 }", "[montecarlo].sensor_noise.theta = -0.1: must be a standard deviation >= 0"),
    ("sensor_noise = { seed = 3 }", "[montecarlo].sensor_noise.seed = 3: not allowed here"),
    ("torque_limit = 0", "[montecarlo].torque_limit = 0: must be a finite number > 0"),
    ("seed = -2", "[montecarlo].seed = -2: must be an integer >= 0"),
])
def test_bad_montecarlo_keys_exit_2(tmp_path, section, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(MC_SCENARIO + "\n[montecarlo]\n" + section + "\n")
    r = wipcas("mc", "--config", cfg, "--out", tmp_path / "x")
    assert r.returncode == 2, r.stderr
    assert match in r.stderr and str(cfg) in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


def test_montecarlo_noise_rate_that_does_not_fit_rk_steps_exit_2(tmp_path):
    """A rule across sections: with integrator = "rk" the held noise must span whole rk steps
    (10 ms here).  (dopri5, the default, steps onto every noise sample: any rate is allowed.)"""
    cfg = tmp_path / "bad.toml"
    cfg.write_text(MC_SCENARIO.replace("t_end = 2.0", 't_end = 2.0\nintegrator = "rk"') +
                   "\n[montecarlo]\nsensor_noise = { theta = 0.002, rate_hz = 30.0 }\n")
    r = wipcas("mc", "--config", cfg, "--out", tmp_path / "x")
    assert r.returncode == 2, r.stderr
    assert "[montecarlo].sensor_noise.rate_hz = 30.0: its period" in r.stderr
    assert "sim.rk_step = 0.01" in r.stderr and str(cfg) in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()
