"""`python -m wipcas sim` / `claims` end to end on a shortened line_rk scenario."""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wipcas.io.config import load_scenario, scenario_to_toml
from wipcas.plots.figures import FIGURES

ROOT = Path(__file__).resolve().parent.parent
REQUIRED_COLUMNS = ["t", "x", "y", "phi", "theta", "v", "omega", "theta_dot",
                    "x_d", "y_d", "phi_d", "v_d", "omega_d", "v_d_dot", "omega_d_dot",
                    "x_e", "y_e", "phi_e", "v_c", "omega_c", "tau_v", "tau_omega", "tau_l", "tau_r",
                    "fhat_s", "ghat_s", "fhat_omega", "ghat_omega",
                    "f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta", "f_s", "g_s"]


def run(*args):
    return subprocess.run([sys.executable, "-m", "wipcas", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    sc = load_scenario(ROOT / "scenarios" / "line_rk.toml")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=2.0))
    cfg = tmp / "short.toml"
    cfg.write_text(scenario_to_toml(sc))
    out = tmp / "run"
    r = run("sim", "--config", cfg, "--out", out)
    assert r.returncode == 0, r.stderr
    return out, r


def test_summary_line(run_dir):
    _, r = run_dir
    line = r.stdout.strip()
    assert "\n" not in line
    for word in ("line_rk", "corrected", "completed", "settle", "max|theta|", "peak torque", "wall"):
        assert word in line


def test_files_exist(run_dir):
    out, _ = run_dir
    for f in ("trajectory.csv", "metrics.json", "claims.md", "scenario.toml", "manifest.json",
              *FIGURES):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f


def test_metrics_keys_and_types(run_dir):
    out, _ = run_dir
    m = json.loads((out / "metrics.json").read_text())
    assert isinstance(m["fell"], bool) and m["fell"] is False
    assert m["t_fall"] is None
    assert isinstance(m["diverged"], bool)
    assert isinstance(m["message"], str)
    assert set(m["final_errors"]) == {"x_e", "y_e", "phi_e"}
    assert all(isinstance(v, float) for v in m["final_errors"].values())
    assert isinstance(m["final_theta"], float)
    assert m["settle_time_s"] is None or isinstance(m["settle_time_s"], float)
    assert isinstance(m["max_abs_theta"], float)
    assert set(m["peak_torque"]) == {"left", "right"}
    assert all(isinstance(v, float) and v > 0 for v in m["peak_torque"].values())
    assert isinstance(m["wall_time_s"], float)
    assert m["variant"] == "corrected" and m["scenario"] == "line_rk"


def test_csv_header_and_rows(run_dir):
    out, _ = run_dir
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for c in REQUIRED_COLUMNS:
        assert c in header, c
    assert len(rows) - 1 == 201                     # t = 0, 0.01, ..., 2.0
    assert float(rows[-1][header.index("t")]) == pytest.approx(2.0)


def test_recorded_scenario_reloads(run_dir):
    out, _ = run_dir
    sc = load_scenario(out / "scenario.toml")
    assert sc.sim.t_end == 2.0 and sc.sim.integrator.value == "rk"


def test_claims_subcommand(run_dir, tmp_path):
    out, _ = run_dir
    md = tmp_path / "claims.md"
    r = run("claims", "--runs", out, "--out", md)
    assert r.returncode == 0, r.stderr
    text = md.read_text()
    for key in "abcde":
        assert f"| ({key}) |" in text
    assert "not applicable (run too short)" in text        # a 2 s run cannot test (a)


def test_config_error_exits_2(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[vehicle]\npreset = "paper"\n[controller]\nk1 = -4.0\n'
                   '[trajectory]\nkind = "line"\nspeed = 1.0\nheading = 0.0\n')
    r = run("sim", "--config", cfg, "--out", tmp_path / "never")
    assert r.returncode == 2
    assert "[controller].k1 = -4.0" in r.stderr and str(cfg) in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "never").exists()


@pytest.mark.slow
def test_fall_exits_3(tmp_path):
    sc = load_scenario(ROOT / "scenarios" / "paper_printed.toml")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=3.0))
    cfg = tmp_path / "p.toml"
    cfg.write_text(scenario_to_toml(sc))
    r = run("sim", "--config", cfg, "--out", tmp_path / "run")
    assert r.returncode == 3, r.stderr
    assert "fell at t = " in r.stdout
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["fell"] is True and isinstance(m["t_fall"], float) and m["settle_time_s"] is None
    text = (tmp_path / "run" / "claims.md").read_text()
    assert "does not hold (fell at 1.13 s)" in text and "not applicable (fell at 1.13 s)" in text


def test_in_process_main(tmp_path, capsys):
    from wipcas.cli.app import main
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[vehicle]\npreset = "paper"\nm_p = true\n[trajectory]\nkind = "line"\n'
                   'speed = 1.0\nheading = 0.0\n')
    assert main(["sim", "--config", str(cfg), "--out", str(tmp_path / "x")]) == 2
    assert "[vehicle].m_p = true" in capsys.readouterr().err


def test_a_closed_pipe_is_not_a_traceback():
    """`wipcas scenarios | head -0`: the reader has left before wipcas writes; it exits quietly."""
    r, w = os.pipe()
    os.close(r)                                    # every write to w now fails with EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "wipcas", "scenarios"], stdout=w,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 0


def test_the_command_line_freezes_its_objects_for_the_exit_only(monkeypatch, capsys):
    """The command line (argv from sys.argv) ends with gc.freeze(), so the interpreter's
    shutdown does not collect the whole run's objects once more; an in-process caller's
    objects stay collectable (its main(argv) freezes nothing)."""
    import gc
    from wipcas.cli.app import main
    before = gc.get_freeze_count()
    assert main(["scenarios"]) == 0
    assert gc.get_freeze_count() == before
    monkeypatch.setattr(sys, "argv", ["wipcas", "scenarios"])
    import signal
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        assert main() == 0
        assert gc.get_freeze_count() > before
    finally:
        gc.unfreeze()
        for s, h in handlers.items():      # the command line leaves them ignored for its exit
            signal.signal(s, h)
    assert "paper" in capsys.readouterr().out


_BLAS_PROBE = """
import os, sys
sys.argv = ["wipcas", "scenarios"]
from wipcas.cli.app import main
code = main()
import numpy
print("RESULT", code, os.environ.get("OPENBLAS_NUM_THREADS"), os.environ.get("MKL_NUM_THREADS"))
"""


@pytest.mark.parametrize("given", [None, "2"])
def test_the_command_line_keeps_blas_to_one_thread_unless_told(given):
    """The command line sets OPENBLAS_NUM_THREADS (and MKL's) to 1 before numpy loads, so
    that a BLAS pool's spinning threads do not take CPU from a study's workers; a value the
    user set is kept, and an in-process main(argv) changes no environment."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", _BLAS_PROBE], env=env, capture_output=True,
                         text=True, timeout=120).stdout
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT")]
    assert line == [f"RESULT 0 {given or '1'} 1"], out[-500:]


def test_in_process_main_leaves_the_environment_alone(monkeypatch, capsys):
    from wipcas.cli.app import main
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert main(["scenarios"]) == 0
    assert "OPENBLAS_NUM_THREADS" not in os.environ
