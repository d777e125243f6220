"""Issue 17, ``[controller] implementation = "qemu"``: the Cortex-M4F build of the firmware
under QEMU in lock-step with the host plant (wipcas.cgen.hil, embedded/qemu/wip_hil.c).

The QEMU runs are slow (a few seconds each) and need arm-none-eabi-gcc and qemu-system-arm:
skipped without them; `make embedded` runs them (embedded/hil_check.py)."""
from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

import wipcas.cgen.hil as hil
import wipcas.cgen.sil  # noqa: F401
from wipcas.base.errors import UsageError
from wipcas.cli.app import main as cli_main
from wipcas.io.config import load_scenario, scenario_to_toml
from wipcas.sim import sampled
from wipcas.sim.outcome import Outcome
from wipcas.sim.run import simulate
from wipcas.sim.scenario import Implementation, Scenario

need_tools = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None
    or shutil.which("gcc") is None, reason="arm-none-eabi-gcc / qemu-system-arm / gcc not installed")


def _qemu(t_end=0.2, tau_max=50.0, precision="single") -> Scenario:
    sc = Scenario.paper("corrected")
    return replace(sc, sim=replace(sc.sim, t_end=t_end),
                   controller=replace(sc.controller, torque_limit=tau_max),
                   implementation="qemu", precision=precision)


def test_qemu_is_an_implementation_with_the_firmware_rules(tmp_path):
    sc = _qemu()
    assert sc.implementation is Implementation.QEMU and sc.implementation.is_firmware
    assert not Implementation.MODEL.is_firmware
    assert 'implementation = "qemu"' in scenario_to_toml(sc)
    with pytest.raises(ValueError, match="controller.implementation = 'qemu': controller.variant"):
        replace(sc, controller=Scenario.paper("printed").controller)
    with pytest.raises(ValueError, match="must be a multiple of the sample time"):
        replace(sc, sim=replace(sc.sim, dt_out=0.0025, rk_step=0.0005, t_end=0.2))


def test_missing_tools_are_one_line_naming_the_option(monkeypatch):
    monkeypatch.setenv("WIPCAS_QEMU", "no-such-qemu-system-arm")
    with pytest.raises(UsageError, match=r"controller.implementation = 'qemu' needs "
                                         r"qemu-system-arm \(not found on PATH"):
        simulate(_qemu())


def test_studies_refuse_qemu(tmp_path, capsys):
    cfg = tmp_path / "q.toml"
    cfg.write_text(scenario_to_toml(_qemu()))
    for cmd in ("mc", "compare"):
        extra = ["--n", "2"] if cmd == "mc" else []
        rc = cli_main([cmd, "--config", str(cfg), *extra, "--out", str(tmp_path / cmd)])
        err = capsys.readouterr().err
        assert rc == 2 and 'implementation = "qemu" runs one short scenario' in err, err


@pytest.mark.slow
@need_tools
def test_qemu_lock_step_run_follows_the_host_firmware_and_counts_instructions():
    sc = _qemu()
    r = simulate(sc)
    m = r.metrics
    assert m["outcome"] in ("completed", "settled") and m["implementation"] == "qemu"
    assert m["n_status"] == 0 and m["precision"] == "single"
    ins = m["qemu_instructions_per_step"]
    assert ins["n"] == 201 and ins["instructions_per_tick"] == 40.0      # 200 samples + the last
    assert 1_000 <= ins["min"] <= ins["median"] <= ins["max"] <= 20_000   # issue 16's budget
    # the same generated C as the host firmware run, on another libm: close, not identical
    f = simulate(replace(sc, implementation="firmware"))
    dth = np.abs(r.columns["theta"] - f.columns["theta"]).max()
    assert dth < 1e-6
    assert np.abs(r.columns["tau_l"] - f.columns["tau_l"]).max() < 1e-4
    # lock-step: a push at 0.1 s reaches the target's torques after it
    pushed = simulate(replace(sc, push=_push()))
    k = int(0.1 / sc.sim.dt_out)
    assert np.array_equal(pushed.columns["tau_l"][:k], r.columns["tau_l"][:k])
    assert not np.array_equal(pushed.columns["tau_l"][k + 1:], r.columns["tau_l"][k + 1:])


def _push():
    from wipcas.sim.scenario import Push
    return Push(t=0.1, theta_dot=0.3)


@pytest.mark.slow
@need_tools
def test_qemu_firmware_fault_and_budget():
    r = simulate(_qemu(tau_max=2e4))              # above the firmware's tau_max range
    m = r.metrics
    assert m["outcome"] == Outcome.FIRMWARE_FAULT.value and "(field tau_max)" in m["message"]
    sc = _qemu()
    r = simulate(replace(sc, sim=replace(sc.sim, max_wall_s=1e-6, t_end=0.5)))
    assert r.metrics["outcome"] == "diverged" and "wall-clock budget" in r.message
    assert r.t[-1] == pytest.approx(sampled.CLOCK_EVERY * 1e-3)
