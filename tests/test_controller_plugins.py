"""Controller families as plug-ins (wipcas.control.registry, docs/controllers.md).

A controller defined OUTSIDE the package (tests/plugins/pd_heading.py: PD balance, velocity
loop, heading loop, its own gains, no adaptive state) registers through the public API and
runs through simulate, `wipcas sim`, `wipcas mc` (1 and 2 workers), `wipcas compare`; the
CLI loads it from WIPCAS_PLUGINS; `wipcas codegen` refuses it (no firmware support).  The
registry validates a family at registration, naming the field."""
from __future__ import annotations

import dataclasses
import importlib
import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wipcas.control import registry
from wipcas.control.registry import ControllerFamily

ROOT = Path(__file__).resolve().parent.parent
PLUGINS = ROOT / "tests" / "plugins"

SCENARIO = """
name = "pd_short"
[vehicle]
preset = "paper"
[controller]
variant = "pd_heading"
[trajectory]
kind = "circle"
radius = 2.0
omega = 0.5
[sim]
t_end = {t_end}
"""
STUDY = """
[montecarlo]
n = 4
seed = 5
distribution = "uniform"
vary = {{ m_p = 0.1, l = 0.1 }}
initial = {{ theta = [-0.1, 0.1] }}
"""


@pytest.fixture()
def pd(monkeypatch):
    """The plug-in module, imported from tests/plugins (outside the package)."""
    monkeypatch.syspath_prepend(str(PLUGINS))
    return importlib.import_module("pd_heading")


def _env(plugins="pd_heading"):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(PLUGINS)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    env.pop("WIPCAS_PLUGINS", None)
    if plugins is not None:
        env["WIPCAS_PLUGINS"] = plugins
    return env


def wipcas(*args, plugins="pd_heading", timeout=600):
    return subprocess.run([sys.executable, "-m", "wipcas", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=_env(plugins))


def _config(tmp_path, t_end=20.0, study=False):
    p = tmp_path / "pd.toml"
    p.write_text(SCENARIO.format(t_end=t_end) + (STUDY.format() if study else ""))
    return p


# --------------------------------------------------------------------------- the registry
def test_builtin_families_are_registered_in_order():
    assert registry.names()[:3] == ("printed", "corrected", "lqr")
    assert registry.get("corrected").firmware is not None
    assert registry.get("printed").firmware is None and registry.get("lqr").firmware is None
    assert registry.get("printed").tuning is None and registry.get("lqr").tuning == "bryson"


def _good(**changes):
    lqr = registry.get("lqr")
    base = dict(name="x_test", gains=lqr.gains, default_gains=lqr.default_gains, law=lqr.law)
    return ControllerFamily(**{**base, **changes})


@pytest.mark.parametrize("changes, exc, field", [
    ({"name": "Bad Name"}, ValueError, ".name"),
    ({"gains": dict}, TypeError, ".gains"),
    ({"law": 3}, TypeError, ".law"),
    ({"figures": ("fig99",)}, ValueError, ".figures"),
    ({"claims": ("z",)}, ValueError, ".claims"),
    ({"used_gains": ("nope",)}, ValueError, ".used_gains"),
    ({"tuning": "magic"}, ValueError, ".tuning"),
    ({"extra_names": ("K",)}, ValueError, ".extra_values"),
    ({"block_size": 0}, ValueError, ".block_size"),
    ({"firmware": "yes"}, TypeError, ".firmware"),
])
def test_a_bad_family_is_refused_naming_the_field(changes, exc, field):
    with pytest.raises(exc, match=field.replace(".", r"\.")):
        _good(**changes)


def test_register_refuses_a_duplicate_and_a_wrong_default():
    with pytest.raises(ValueError, match="already registered"):
        registry.register(_good(name="corrected"))
    with pytest.raises(TypeError, match="default_gains"):
        registry.register(_good(default_gains=lambda: 1.0))
    with pytest.raises(ValueError, match="must be one of"):
        registry.get("no_such_family")


@pytest.mark.slow
def test_an_unknown_variant_in_a_scenario_file_names_the_registered_ones(tmp_path):
    r = wipcas("sim", "--config", _config(tmp_path, 1.0), "--out", tmp_path / "o", plugins=None)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert '[controller].variant = "pd_heading"' in r.stderr and "'corrected'" in r.stderr
    assert "WIPCAS_PLUGINS" in r.stderr


@pytest.mark.slow
def test_a_failing_plugin_is_one_line_exit_2(tmp_path):
    r = wipcas("sim", "--config", _config(tmp_path, 1.0), "--out", tmp_path / "o",
               plugins="pd_heading,no_such_plugin_module")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no_such_plugin_module" in lines[0] and "WIPCAS_PLUGINS" in lines[0]
    assert not (tmp_path / "o").exists()


def _family_name(name):
    return registry.get(name).name


def test_a_spawned_worker_loads_wipcas_plugins(monkeypatch):
    """spawn (and Dask) workers do not inherit the registry: get() loads WIPCAS_PLUGINS."""
    monkeypatch.setenv("WIPCAS_PLUGINS", "pd_heading")
    monkeypatch.syspath_prepend(str(PLUGINS))      # spawn passes sys.path to the child
    assert "pd_heading" not in sys.modules or registry.find("pd_heading") is not None
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        assert pool.apply(_family_name, ("pd_heading",)) == "pd_heading"


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_plugin_balances_the_paper_vehicle_through_simulate(pd):
    from wipcas.sim.run import simulate
    from wipcas.sim.scenario import Scenario
    sc = Scenario.paper("pd_heading")
    assert sc.controller.n_adaptive == 0
    assert sc.controller.param_names()[-8:] == [f.name for f in dataclasses.fields(pd.PdGains)]
    r = simulate(sc)
    m = r.metrics
    # stated bounds (docs/controllers.md): settles (|x_e|,|y_e| < 2 cm, |phi_e|,|theta| <
    # 0.02 rad for good) within 12 s, never tilts beyond the initial 0.15 rad, peak < 20 N m
    assert m["outcome"] == "settled" and m["settle_time_s"] < 12.0, m
    assert m["max_abs_theta"] <= 0.15 + 1e-9
    assert max(m["peak_torque"].values()) < 20.0
    late = r.t >= 15.0
    assert np.max(np.abs(r.columns["theta"][late])) < 1e-3
    # the law is the one declared: tau_v = k_theta theta + k_theta_dot theta_dot + k_v e_v
    g = sc.controller.gains
    c = r.columns
    tau_v = g.k_theta * c["theta"] + g.k_theta_dot * c["theta_dot"] + g.k_v * c["e_v"]
    np.testing.assert_allclose(c["tau_v"], tau_v, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c["tau_l"] + c["tau_r"], c["tau_v"], rtol=1e-9, atol=1e-9)
    assert set(r.plot()) == {"fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig_torques"}


@pytest.mark.slow
def test_plugin_through_wipcas_sim(tmp_path):
    out = tmp_path / "run"
    r = wipcas("sim", "--config", _config(tmp_path), "--out", out)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["variant"] == "pd_heading" and m["outcome"] == "settled"
    assert sorted(p.name for p in out.glob("*.png")) == sorted(
        f"{n}.png" for n in ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig_torques"))
    claims = (out / "claims.md").read_text()
    assert "plug-in pd_heading" in claims and "not claimed for this variant" in claims
    toml = (out / "scenario.toml").read_text()
    assert 'variant = "pd_heading"' in toml and "k_theta = 250.0" in toml
    # the written scenario replays to the same trajectory
    again = tmp_path / "again"
    r2 = wipcas("sim", "--config", out / "scenario.toml", "--out", again)
    assert r2.returncode == 0, r2.stderr
    assert (again / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_plugin_through_wipcas_mc(tmp_path, workers):
    out = tmp_path / "mc"
    r = wipcas("mc", "--config", _config(tmp_path, 6.0, study=True), "--out", out,
               "--workers", workers, "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["n"] == 4 and s["n_fell"] == 0 and s["n_diverged"] == 0, s


@pytest.mark.slow
def test_plugin_through_wipcas_compare(tmp_path):
    out = tmp_path / "cmp"
    r = wipcas("compare", "--config", _config(tmp_path, 4.0), "--out", out)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "comparison.json").read_text())
    assert list(doc["runs"]) == ["printed", "corrected", "lqr", "pd_heading"]
    assert doc["runs"]["pd_heading"]["outcome"] != "fell"
    assert doc["gains"]["pd_heading"]["k_theta"] == 250.0
    assert "| pd_heading |" in (out / "comparison.md").read_text()


@pytest.mark.slow
def test_codegen_refuses_a_family_without_firmware_support(tmp_path):
    r = wipcas("codegen", "--config", _config(tmp_path, 1.0), "--out", tmp_path / "fw",
               "--tau-max", "20")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "declares no firmware support" in lines[0], r.stderr
    assert not (tmp_path / "fw").exists()
