"""Issue 17: software-in-the-loop, ``[controller] implementation = "model" | "firmware"``.

The generated firmware (``wipcas codegen``'s C, compiled ``gcc -std=c99 -O2``) in the
sampled-data loop of :mod:`wipcas.sim.sampled`: the double build against
``simulate_discrete``, the C loop against its Python twin, statuses and faults, the
configuration keys, the study columns, the compile cache and threads.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import wipcas.cgen.sil as sil
from wipcas.cli.exitcodes import FIRMWARE_FAULT, for_outcome
from wipcas.io.config import ConfigError, load_scenario, scenario_from_dict, scenario_to_toml
from wipcas.sim import compiler, discrete, sampled
from wipcas.sim.outcome import Outcome
from wipcas.sim.run import simulate, simulate_batch
from wipcas.sim.scenario import Implementation, Noise, Precision, Push, Scenario, SimOptions

ROOT = Path(__file__).resolve().parents[1]
USER = ROOT / "scenarios" / "vehicles" / "heavy_short_tuned.toml"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")


def _fw(sc: Scenario, tau_max: float, t_end: float, precision="double", **changes) -> Scenario:
    return replace(sc, controller=replace(sc.controller, torque_limit=tau_max),
                   sim=replace(sc.sim, t_end=t_end), implementation="firmware",
                   precision=precision, **changes)


@pytest.fixture(scope="module")
def paper():
    return _fw(Scenario.paper("corrected"), 50.0, 2.0)


@pytest.fixture(scope="module")
def user():
    return _fw(load_scenario(USER), 10.0, 2.0)


# ------------------------------------------------------------------ equality with the references
@pytest.mark.slow
@pytest.mark.parametrize("which", ["paper", "user"])
def test_double_firmware_loop_is_simulate_discrete_bit_for_bit(which, paper, user):
    sc = paper if which == "paper" else user
    r = simulate(sc)                          # dispatches to the firmware loop
    assert r.metrics["implementation"] == "firmware" and r.metrics["precision"] == "double"
    d = discrete.simulate_discrete(sc, t_end=sc.sim.t_end, tau_max=sc.controller.torque_limit)
    assert not d.fell and r.metrics["outcome"] in ("settled", "completed")
    m = int(round(sc.sim.dt_out / discrete.DT))
    assert r.states.shape == d.x[::m].shape
    assert np.array_equal(r.states, d.x[::m])                       # every bit
    tau = np.column_stack([r.columns["tau_l"], r.columns["tau_r"]])[:-1]
    assert np.array_equal(tau, d.tau[::m])
    assert np.array_equal(r.columns["status"], np.zeros(len(r.t)))


def test_model_implementation_python_loop_is_simulate_discrete(paper):
    sc = replace(paper, sim=replace(paper.sim, t_end=0.5))
    r = sampled.simulate_sampled(sc, sampled.ModelImplementation(sc))
    d = discrete.simulate_discrete(sc, t_end=0.5, tau_max=50.0)
    assert r.metrics["implementation"] == "model"
    assert np.array_equal(r.states, d.x[::10])


@pytest.mark.parametrize("precision", ["single", "double"])
def test_c_loop_equals_python_twin_with_noise_and_push(paper, precision):
    sc = replace(paper, precision=precision, sim=replace(paper.sim, t_end=0.6),
                 noise=Noise(theta=0.002, theta_dot=0.01, seed=3, rate_hz=100.0),
                 push=Push(t=0.3, theta_dot=0.2))
    fast = sampled.simulate_sampled(sc)
    slow = sampled.simulate_sampled(sc, python_loop=True)
    assert fast.columns.keys() == slow.columns.keys()
    for k in fast.columns:
        assert np.array_equal(fast.columns[k], slow.columns[k]), k
    assert fast.metrics["n_saturated"] == slow.metrics["n_saturated"]
    # the push and the noise act: not the quiet run
    quiet = sampled.simulate_sampled(replace(sc, noise=Noise(), push=None))
    assert not np.array_equal(quiet.columns["theta_dot"], fast.columns["theta_dot"])


def test_float_firmware_is_float_and_close_to_double(paper):
    s = simulate(replace(paper, precision="single"))
    d = simulate(paper)
    dth = np.abs(s.columns["theta"] - d.columns["theta"]).max()
    assert 0 < dth < 1e-4          # not the double build, but close to it
    assert np.array_equal(s.columns["tau_l"], s.columns["tau_l"].astype(np.float32))


# ------------------------------------------------------------------ statuses and faults
@pytest.mark.parametrize("field, change", [
    ("tau_max", {"torque_limit": 2e4}),               # above WIP_TAU_MAX_MAX = 1e4
    ("k1", {"gains_k1": 1e7}),                         # a gain above its range
])
def test_config_the_firmware_refuses_is_a_firmware_fault(paper, field, change):
    ctrl = paper.controller
    if "torque_limit" in change:
        ctrl = replace(ctrl, torque_limit=change["torque_limit"])
    else:
        ctrl = replace(ctrl, gains=replace(ctrl.gains, k1=change["gains_k1"]))
    r = simulate(replace(paper, controller=ctrl))
    m = r.metrics
    assert m["outcome"] == "firmware_fault" == Outcome.FIRMWARE_FAULT.value
    assert m["firmware_init"] == "WIP_ERR_CONFIG" and f"(field {field})" in m["message"]
    assert m["n_status"] == 1 and not m["fell"] and not m["diverged"]
    assert for_outcome(m["outcome"]) == FIRMWARE_FAULT == 6


def test_rejected_samples_are_recorded_and_the_physics_ends_the_run(paper):
    # |y| above input_limit = 1e6 at every sample: WIP_ERR_RANGE, zero torque, the vehicle falls
    sc = replace(paper, sim=replace(paper.sim, t_end=4.0), noise=Noise(x=1e8, seed=1))
    r = simulate(sc)
    m = r.metrics
    assert m["outcome"] == "fell" and m["n_status"] > 100
    assert m["status_events"][0] == {"t": 0.0, "status": "WIP_ERR_RANGE"}
    st = r.columns["status"]
    assert np.all(r.columns["tau_l"][st != 0] == 0) and np.all(r.columns["tau_r"][st != 0] == 0)
    assert set(st) <= {0.0, 5.0} and np.mean(st == 5) > 0.9    # a rare draw below 1e6 passes
    assert r.t_fall == pytest.approx(r.t[-1]) and abs(r.columns["theta"][-1]) >= np.pi / 2


def test_wall_clock_budget_ends_a_firmware_run_as_budget(paper):
    # [sim] max_wall_s inside the C loop and its Python twin: both read the clock every
    # CLOCK_EVERY samples, so a budget no run can meet ends both at the first check
    from wipcas.sim.outcome import Stop
    sc = replace(paper, sim=replace(paper.sim, max_wall_s=1e-6))
    full = sampled.simulate_sampled(paper)
    runs = []
    for python_loop in (False, True):
        r = sampled.simulate_sampled(sc, python_loop=python_loop)
        runs.append(r)
        assert r.stop is Stop.BUDGET and r.diverged and not r.fell, r.message
        assert r.metrics["outcome"] == "diverged"
        assert "wall-clock budget sim.max_wall_s = 1e-06 s exceeded" in r.message
        k = sampled.CLOCK_EVERY                  # the sample it stopped after
        assert r.t[-1] == pytest.approx(k * 1e-3) and len(r.t) < len(full.t)
        grid = k // 10 + 1                       # the output-grid rows before it
        assert np.array_equal(r.states[:grid], full.states[:grid])   # the same run, cut short
    for k_ in runs[0].columns:                   # the C loop and its twin stop alike
        assert np.array_equal(runs[0].columns[k_], runs[1].columns[k_]), k_
    model = sampled.simulate_sampled(sc, sampled.ModelImplementation(sc))
    assert model.stop is Stop.BUDGET and model.t[-1] == pytest.approx(k * 1e-3)


def test_stopping_statuses_match_the_driver(paper):
    lib = sampled.FirmwareImplementation(paper).lib
    assert [s for s in range(12) if lib.wip_sil_stopping(s)] == list(sampled.STOPPING)
    from wipcas.cgen.config import INPUT_LIMIT_DEFAULT
    assert sampled.INPUT_LIMIT == INPUT_LIMIT_DEFAULT


@pytest.mark.slow
def test_cli_fault_exit_code_and_run_dir(tmp_path):
    text = (ROOT / "scenarios" / "paper.toml").read_text().replace(
        'variant = "corrected"', 'variant = "corrected"\ntorque_limit = 2e4\n'
        'implementation = "firmware"\nprecision = "double"', 1)
    cfg = tmp_path / "fault.toml"
    cfg.write_text(text)
    r = subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg), "--out",
                        str(tmp_path / "run"), "--format", "none"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 6, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["outcome"] == "firmware_fault" and "tau_max" in m["message"]


# ------------------------------------------------------------------ configuration
def test_toml_keys_validate_and_round_trip():
    base = {"vehicle": {"preset": "paper"}, "trajectory": {"kind": "circle", "radius": 2.0, "omega": 0.5},
            "controller": {"torque_limit": 30.0, "implementation": "firmware"}}
    sc = scenario_from_dict(base)
    assert sc.implementation is Implementation.FIRMWARE and sc.precision is Precision.SINGLE
    assert scenario_from_dict({**base, "controller": {}}).implementation is Implementation.MODEL
    import tomllib
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(replace(sc, precision="double"))))
    assert again.implementation is Implementation.FIRMWARE and again.precision is Precision.DOUBLE
    with pytest.raises(ConfigError, match=r'\[controller\]\.implementation = "hil": must be one of'):
        scenario_from_dict({**base, "controller": {"implementation": "hil"}})
    assert scenario_from_dict({**base, "controller": {"torque_limit": 30.0, "implementation": "qemu"}}
                              ).implementation is Implementation.QEMU
    with pytest.raises(ConfigError, match=r"\[controller\]\.precision"):
        scenario_from_dict({**base, "controller": {"precision": "half"}})
    with pytest.raises(ConfigError, match="only the corrected controller"):
        scenario_from_dict({**base, "controller": {"variant": "lqr", "implementation": "firmware"}})
    with pytest.raises(ConfigError, match="multiple of the sample time"):
        scenario_from_dict({**base, "sim": {"dt_out": 0.0125, "t_end": 20.0, "rk_step": 0.0125}})


def test_firmware_needs_a_finite_torque_limit():
    sc = replace(Scenario.paper("corrected"), implementation="firmware")
    with pytest.raises(ValueError, match="finite .controller. torque_limit"):
        simulate(sc)


# ------------------------------------------------------------------ studies
def test_study_rows_have_saturation_and_status_counts(paper):
    from wipcas.studies.batch import RESULT_COLUMNS, Batch, run_chunk
    from wipcas.studies.sampling import RunPoint
    assert RESULT_COLUMNS[-2:] == ("n_saturated", "n_status")
    base = replace(paper, sim=replace(paper.sim, t_end=1.0))
    batch = Batch(base, torque_limit=5.0)
    assert isinstance(batch.kit, sampled.FirmwareKit)
    rows = run_chunk(batch, [RunPoint(0, (), None)])
    assert rows[0]["n_saturated"] > 0 and rows[0]["n_status"] == 0
    assert rows[0]["peak_torque"] <= 5.0
    model = run_chunk(Batch(replace(base, implementation="model"), torque_limit=5.0),
                      [RunPoint(0, (), None)])
    assert model[0]["n_status"] == 0 and model[0]["n_saturated"] > 0


def test_simulate_batch_keeps_order_with_mixed_implementations(paper):
    short = replace(paper, sim=replace(paper.sim, t_end=0.5))
    model = replace(short, implementation="model", sim=SimOptions(t_end=0.5))
    out = simulate_batch([short, model, short])
    assert [r.metrics["implementation"] if "implementation" in r.metrics else "model"
            for r in out] == ["firmware", "model", "firmware"]
    assert np.array_equal(out[0].states, out[2].states)


def test_threads_get_their_own_firmware(paper):
    sc = replace(paper, precision="single", sim=replace(paper.sim, t_end=1.0))
    scs = [replace(sc, initial=replace(sc.initial, theta=th)) for th in (0.05, 0.1, 0.15, 0.2)]
    seq = [simulate(s).states for s in scs]
    par = [None] * len(scs)

    def work(i):
        for _ in range(3):
            par[i] = simulate(scs[i]).states

    ts = [threading.Thread(target=work, args=(i,)) for i in range(len(scs))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout=300)
    assert all(np.array_equal(a, b) for a, b in zip(seq, par))


# ------------------------------------------------------------------ build and cache
@pytest.mark.slow
@pytest.mark.parametrize("single", [1, 0])
def test_kit_compiles_warning_free(compile_kit, paper, single):
    r = compile_kit(sil.firmware_kit(paper), single)
    assert r.returncode == 0, r.stderr[-3000:]


def test_kit_is_the_same_for_every_run_of_a_study(paper):
    other = replace(paper, vehicle=replace(paper.vehicle, m_p=3.3), name="run_7",
                    initial=replace(paper.initial, theta=0.1))
    assert sil.firmware_kit(paper) == sil.firmware_kit(other)
    assert sil.firmware_kit(paper) != sil.firmware_kit(replace(paper, actuation="body"))


def test_compiled_library_checks_its_cache_entry(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(compiler.ENV_CACHE, str(tmp_path))
    files = (("f.c", "int wip_answer(void) { return 42; }\n"),)
    lib = compiler.compiled_library(files, "t", ("-std=c99", "-O2"), ["wip_answer"])
    assert compiler.check_entry(lib, lib.name.split("_")[-1][:-3]) is None
    lib.write_bytes(b"garbage")
    again = compiler.compiled_library(files, "t", ("-std=c99", "-O2"), ["wip_answer"])
    assert again == lib and "rebuilding" in capsys.readouterr().err
    import ctypes
    assert ctypes.CDLL(str(lib)).wip_answer() == 42
    with pytest.raises(compiler.BuildError, match="compiling"):
        compiler.compiled_library((("g.c", "not C"),), "t", ("-std=c99",), ["x"])


def test_stats_and_figures_know_the_new_outcome():
    from wipcas.studies.figures import COLOURS
    from wipcas.studies.stats import summarise, summary_text
    rows = [{"outcome": "firmware_fault", "settle_time_s": None},
            {"outcome": "settled", "settle_time_s": 3.0}]
    s = summarise(rows, 1.0, "local")
    assert s["n_firmware_fault"] == 1 and s["n_settled"] == 1
    assert "1 firmware faults" in summary_text(s)
    assert "firmware_fault" in COLOURS


@pytest.mark.slow
def test_dask_workers_build_the_firmware_from_the_kit(paper):
    """The batch carries the kit; each Dask worker process compiles (or loads from its cache)
    the library itself and gives the local rows, value for value."""
    distributed = pytest.importorskip("distributed")
    from wipcas.studies.backends import DaskBackend, LocalBackend
    from wipcas.studies.montecarlo import plan, run_points
    from wipcas.studies.spec import MonteCarloSpec
    base = replace(paper, precision="single", sim=replace(paper.sim, t_end=1.0))
    spec = MonteCarloSpec(n=6, seed=2, vary=(("m_p", 0.2), ("l", 0.2)))
    batch, points = plan(base, spec)
    local = run_points(batch, points, LocalBackend(1))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        dask = DaskBackend(cluster.scheduler_address)
        try:
            remote = run_points(batch, points, dask)
            registered = dask.client.run(
                lambda: __import__("wipcas.sim.sampled", fromlist=["x"])._kit_writer is None)
        finally:
            dask.close()
    assert remote == local
    assert all(r["n_status"] == 0 for r in local) and len({r["final_position_error"] for r in local}) > 1
    assert all(registered.values())   # the workers never wrote C: the kit came with the batch
