"""Issue 10, case by case: damaged run directories, atomic outputs, SIGINT, non-finite runs,
the settle dwell, figures, and the exit codes (the generated corpus is test_cli_corpus.py)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from wipcas.cli import exitcodes
from wipcas.base import interrupt
from wipcas.base.errors import RunDirError
from wipcas.sim.metrics import settle_time
from wipcas.io.rundir import read_csv, read_run

from test_cli_corpus import run_cli, scenario_text

ROOT = Path(__file__).resolve().parent.parent


def _digest(d: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    """A complete tiny run directory (no figures)."""
    tmp = tmp_path_factory.mktemp("good")
    cfg = tmp / "ok.toml"
    cfg.write_text(scenario_text())
    out = tmp / "run"
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "none"])
    assert rc == 0, err
    return out


def _copy(good_run, tmp_path) -> Path:
    d = tmp_path / "copy"
    shutil.copytree(good_run, d)
    return d


# --------------------------------------------------------------------------- damaged run dirs
def _claims(run_dir, tmp_path):
    return run_cli(["claims", "--runs", str(run_dir), "--out", str(tmp_path / "claims.md")])


def test_claims_on_a_good_run(good_run, tmp_path):
    rc, out, err = _claims(good_run, tmp_path)
    assert rc == 0, err
    assert (tmp_path / "claims.md").is_file()


@pytest.mark.parametrize("damage, words", [
    ("bad_json", "does not match manifest.json"),
    ("csv_cut_mid_row", "does not match manifest.json"),
    ("csv_header_only", "does not match manifest.json"),
    ("csv_empty", "does not match manifest.json"),
    ("no_manifest", "no manifest.json"),
    ("manifest_garbage", "damaged manifest"),
    ("missing_metrics", "listed in manifest.json but missing"),
    ("not_a_dir", "not a directory"),
])
def test_claims_refuses_damaged_run_dirs(good_run, tmp_path, damage, words):
    d = _copy(good_run, tmp_path)
    csv_text = (d / "trajectory.csv").read_text()
    if damage == "bad_json":
        (d / "metrics.json").write_text('{"scenario": ')
    elif damage == "csv_cut_mid_row":
        (d / "trajectory.csv").write_text(csv_text[: len(csv_text) // 2])
    elif damage == "csv_header_only":
        (d / "trajectory.csv").write_text(csv_text.splitlines()[0] + "\n")
    elif damage == "csv_empty":
        (d / "trajectory.csv").write_text("")
    elif damage == "no_manifest":
        (d / "manifest.json").unlink()
    elif damage == "manifest_garbage":
        (d / "manifest.json").write_bytes(b"\xff\x00garbage")
    elif damage == "missing_metrics":
        (d / "metrics.json").unlink()
    elif damage == "not_a_dir":
        shutil.rmtree(d)
        d.write_text("x")
    rc, _, err = _claims(d, tmp_path)
    assert rc == exitcodes.USAGE, err
    assert "Traceback" not in err and words in err and "\n" not in err.strip()
    assert not (tmp_path / "claims.md").exists()


@pytest.mark.parametrize("content, words", [
    ("", "empty file"),
    ("t,x\n", "header only"),
    ("t,x\n0.0,1.0\n0.0", "line 3 has 1 fields"),
    ("t,x\n0.0,1.0\n0.01,", "not a number"),
    ("t,x\n0.0,abc\n", "not a number"),
    ("x,y\n1,2\n", "no column 't'"),
])
def test_read_csv_refuses_damaged_files(tmp_path, content, words):
    p = tmp_path / "trajectory.csv"
    p.write_text(content)
    with pytest.raises(RunDirError, match=words):
        read_csv(p)


def test_consistent_manifest_but_damaged_metrics_is_refused(good_run, tmp_path):
    """Even a directory whose manifest was rewritten to match is checked for content."""
    from wipcas.io.rundir import write_manifest
    d = _copy(good_run, tmp_path)
    (d / "metrics.json").write_text("[1, 2]")
    write_manifest(d)
    with pytest.raises(RunDirError, match="expected a JSON object"):
        read_run(d)


# --------------------------------------------------------------------------- atomic outputs
def test_failed_write_leaves_the_earlier_result(good_run, tmp_path, monkeypatch):
    d = _copy(good_run, tmp_path)
    before = _digest(d)
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text(name="second"))
    import wipcas.plots.figures as figs

    def boom(*a, **k):
        raise RuntimeError("figure failure")
    monkeypatch.setattr(figs, "write_figures", boom)
    # a bug is not hidden (exit 70, named as an internal error, not a usage error) ...
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(d)])
    assert rc == 70 and "internal error: RuntimeError: figure failure" in err, err
    assert _digest(d) == before                                 # ... and nothing is lost
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy", "ok.toml"]


def test_interrupt_while_writing_leaves_the_earlier_result(good_run, tmp_path, monkeypatch):
    d = _copy(good_run, tmp_path)
    before = _digest(d)
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text(name="second"))
    import wipcas.io.rundir as outputs
    real = outputs.write_csv

    def partial(columns, path):
        real(columns, path)
        raise KeyboardInterrupt
    monkeypatch.setattr(outputs, "write_csv", partial)
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(d), "--format", "none"])
    assert rc == exitcodes.INTERRUPTED and err.strip().startswith("wipcas: interrupted")
    assert _digest(d) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy", "ok.toml"]


def test_a_new_run_replaces_the_old_one_completely(good_run, tmp_path):
    d = _copy(good_run, tmp_path)
    (d / "fig5_xy.png").write_bytes(b"stale figure of an earlier run")
    from wipcas.io.rundir import write_manifest
    write_manifest(d)
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text(name="second"))
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(d), "--format", "none"])
    assert rc == 0, err
    assert not (d / "fig5_xy.png").exists()                    # no mix of old and new files
    assert json.loads((d / "metrics.json").read_text())["scenario"] == "second"
    read_run(d)


# --------------------------------------------------------------------------- SIGINT
#: minutes of cvodes work (tight BDF over 10^4 s): a run that is surely interrupted mid-way
LONG = scenario_text().replace("t_end = 0.05\ndt_out = 0.01", "t_end = 10000.0\ndt_out = 0.1\n"
                                "integrator = \"cvodes\"\nrtol = 1e-12\natol = 1e-13\n"
                                "method = \"bdf\"").replace(
    "max_wall_s = 20.0", "max_wall_s = 600.0")


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_sigint_during_a_run_exits_130_and_keeps_earlier_results(good_run, tmp_path):
    d = _copy(good_run, tmp_path)
    before = _digest(d)
    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG)
    proc = subprocess.Popen([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg),
                             "--out", str(d), "--format", "none"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # interrupt once it has loaded and is integrating (CPU time, not wall time)
        while proc.poll() is None and _cpu_seconds(proc.pid) < 4.0:
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == exitcodes.INTERRUPTED, (out, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err and out == ""
    assert _digest(d) == before                    # earlier results intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy", "long.toml"]


@pytest.mark.slow
def test_sigint_inside_the_integration_is_not_a_result(tmp_path):
    """The SIGINT arrives while CasADi integrates (it may be caught inside the RHS call and
    turned into an integrator failure): simulate() must raise KeyboardInterrupt, with the
    flag of wipcas.base.interrupt set, never return a 'failed' result."""
    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG)
    script = textwrap.dedent(f"""
        import json, os, signal, threading
        from wipcas import interrupt
        from wipcas.sim.run import simulate
        from wipcas.io.config import load_scenario
        sc = load_scenario({str(cfg)!r})
        simulate(load_scenario({str(tmp_path / 'short.toml')!r}))   # loads and builds
        threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            r = simulate(sc)
            print(json.dumps({{"result": r.message}}))
        except KeyboardInterrupt:
            print(json.dumps({{"interrupted": interrupt.interrupted()}}))
    """)
    (tmp_path / "short.toml").write_text(scenario_text())
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"interrupted": True}, r.stdout


def test_interrupt_flag():
    with interrupt.guard():
        assert not interrupt.interrupted()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)                 # the handler runs at the next bytecode
        assert interrupt.interrupted()
        with pytest.raises(KeyboardInterrupt):
            interrupt.raise_if_interrupted()
    assert signal.getsignal(signal.SIGINT) is not interrupt._handler   # restored


def _swig_like_call():
    """What a SWIG wrapper does when the signal's handler raises inside it (CasADi's
    DM.__array__): the KeyboardInterrupt comes back as another exception."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)
    except KeyboardInterrupt as err:
        raise SystemError("<function DM.__array__> returned a result with an exception set") \
            from err


def test_a_signal_that_c_code_turned_into_another_exception_is_still_the_signal():
    # CI caught this: a SIGINT inside CasADi's DM.__array__ left simulate() as SystemError
    with pytest.raises(interrupt.Interrupted) as info:
        with interrupt.guard():
            _swig_like_call()
    assert info.value.signum == signal.SIGINT and isinstance(info.value.__cause__, SystemError)
    with pytest.raises(ValueError):              # without a signal, an error stays that error
        with interrupt.guard():
            raise ValueError("not a signal")


def test_a_signal_in_an_import_locks_callback_waits_until_it_returns():
    # make test caught this: a SIGINT in importlib's module-lock callback (a weakref
    # callback) printed "Exception ignored in ... _get_module_lock.<locals>.cb" on stderr
    code = compile("def cb(handler, done):\n    handler(2, __import__('sys')._getframe())\n"
                   "    done.append('cb')\n", "<frozen importlib._bootstrap>", "exec")
    ns: dict = {}
    exec(code, ns)
    done: list = []
    previous = interrupt.install()
    try:
        with pytest.raises(interrupt.Interrupted) as info:
            ns["cb"](interrupt._handler, done)     # the callback runs to its end ...
            deadline = time.monotonic() + 10       # ... and the signal comes right after it
            while time.monotonic() < deadline:
                time.sleep(0.001)
        assert done == ["cb"] and info.value.signum == signal.SIGINT
    finally:
        interrupt.restore(previous)


def test_deferred_holds_a_signal_until_the_block_ends():
    done = []
    with pytest.raises(interrupt.Interrupted) as info:
        with interrupt.deferred():
            with interrupt.deferred():             # nested: held until the outer one ends
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.2)
                done.append("inner")
            done.append("outer")
    assert done == ["inner", "outer"] and info.value.signum == signal.SIGINT
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler     # restored
    with interrupt.deferred():                     # no signal: nothing raised
        done.append("quiet")
    with pytest.raises(interrupt.Interrupted) as info:   # an error the signal caused
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            raise ImportError("half an import")
    assert isinstance(info.value.__cause__, ImportError)


# --------------------------------------------------------------------------- non-finite runs
@pytest.mark.slow
@pytest.mark.parametrize("section, key", [
    ("vehicle", "m_p"), ("vehicle", "J_w"), ("vehicle", "r"), ("controller", "k1"),
    ("controller.nominal", "l"), ("initial", "x_e"), ("trajectory", "omega"),
    ("trajectory", "radius")])
def test_1e308_is_reported_as_diverged_with_its_time(tmp_path, section, key):
    cfg = tmp_path / "c.toml"
    cfg.write_text(scenario_text(section, key, "1e308"))
    out = tmp_path / "run"
    fmt = "png" if key == "radius" else "none"      # the figure case: radius = 1e308
    rc, stdout, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", fmt])
    assert rc == exitcodes.DIVERGED, err
    m = json.loads((out / "metrics.json").read_text(),
                   parse_constant=lambda c: pytest.fail(f"metrics.json holds {c}"))
    assert m["outcome"] == "diverged" and m["diverged"] is True and m["fell"] is False
    assert isinstance(m["t_diverged"], float) and "diverged" in stdout
    assert len(stdout.strip().splitlines()) == 1
    assert (out / "manifest.json").is_file()
    assert (out / "fig_torques.png").is_file() == (fmt == "png")


def test_metrics_of_nan_columns_are_null_and_diverged():
    from wipcas.sim.result import SimResult
    from wipcas.sim.metrics import compute_metrics
    from wipcas.sim.scenario import Scenario
    sc = Scenario.paper()
    t = np.arange(5) * 0.01
    cols = {n: np.zeros(5) for n in ("x_e", "y_e", "phi_e", "theta", "tau_l", "tau_r")}
    cols["t"] = t
    cols["tau_l"] = np.array([1.0, np.nan, np.nan, np.nan, np.nan])
    cols["theta"] = np.array([0.1, 0.1, np.inf, np.nan, np.nan])
    r = SimResult(t, cols, False, None, False, "completed", 0.1, sc)
    m = compute_metrics(r)
    assert m["outcome"] == "diverged" and m["t_diverged"] == pytest.approx(0.01)
    assert m["final_theta"] is None and m["peak_torque"]["left"] == 1.0
    assert m["settle_time_s"] is None
    json.dumps(m, allow_nan=False)


# --------------------------------------------------------------------------- settle dwell
def test_settle_needs_the_dwell():
    t = np.arange(0, 25.001, 0.01)
    # oscillates by +-0.3 m, but the last 0.04 s happen to lie inside the band
    x = 0.3 * np.sin(2 * np.pi * t / 0.5)
    x[-5:] = 0.0
    ok = np.abs(x) < 0.02
    assert settle_time(t, ok, dwell=0.0) == pytest.approx(24.96)       # the old, wrong answer
    assert settle_time(t, ok, dwell=2.0) is None
    x2 = np.where(t < 10, 0.3 * np.sin(t), 0.0)
    assert settle_time(t, np.abs(x2) < 0.02, dwell=2.0) == pytest.approx(10.0)


def test_settle_dwell_is_a_setting_stated_in_metrics(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(scenario_text("sim", "settle_dwell_s", "0.5"))
    out = tmp_path / "run"
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "none"])
    assert rc == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["settle_dwell_s"] == 0.5 and "settle_dwell_s = 0.5 s" in m["settle_criterion"]
    assert m["outcome"] in ("settled", "completed")


# --------------------------------------------------------------------------- exit codes
def test_fall_exits_3_and_says_when(tmp_path):
    cfg = tmp_path / "c.toml"
    text = scenario_text("initial", "theta", "1.4").replace("t_end = 0.05", "t_end = 3.0")
    cfg.write_text(text.replace('gains = "defaults"', 'gains = "defaults"\ntorque_limit = 0.5'))
    out = tmp_path / "run"
    rc, stdout, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "none"])
    assert rc == exitcodes.FELL, (stdout, err)
    m = json.loads((out / "metrics.json").read_text())
    assert m["outcome"] == "fell" and isinstance(m["t_fall"], float) and "fell at t = " in stdout


# --------------------------------------------------------------------------- figures
@pytest.fixture(scope="module")
def short_result():
    import dataclasses

    from wipcas.sim.run import simulate
    from wipcas.sim.scenario import Scenario
    sc = Scenario.paper()
    return simulate(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.5)))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["mixed", "all_nan"])
def test_figures_never_fail_on_non_finite_or_huge_values(short_result, case, tmp_path):
    """Columns poisoned in their second half by nan, +inf, -inf, 1e308, -1e308 (in turn),
    or NaN throughout: every figure is still written."""
    from wipcas.plots.figures import FIGURE_NAMES, write_figures
    poisons = [np.nan, np.inf, -np.inf, 1e308, -1e308]
    cols = {k: np.array(v, dtype=float) for k, v in short_result.columns.items()}
    for i, k in enumerate(sorted(cols)):
        if k != "t":
            if case == "all_nan":
                cols[k][:] = np.nan
            else:
                cols[k][len(cols[k]) // 2:] = poisons[i % len(poisons)]
    info = {**short_result.metrics, "torque_limit_Nm": 20.0}
    paths = write_figures(cols, info, tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{n}.png" for n in FIGURE_NAMES)
    assert all(p.stat().st_size > 0 for p in paths)


@pytest.mark.slow
def test_png_resolution_formats_and_units(short_result, tmp_path):
    from PIL import Image

    from wipcas.plots.figures import DPI, FIGURE_NAMES, plot_all, write_figures
    assert DPI >= 200
    write_figures(short_result.columns, short_result.metrics, tmp_path, formats=("png", "svg", "pdf"))
    for n in FIGURE_NAMES:
        dpi = Image.open(tmp_path / f"{n}.png").info["dpi"]
        assert min(dpi) >= 199.5, (n, dpi)
        assert (tmp_path / f"{n}.svg").read_text().lstrip().startswith("<?xml")
        assert (tmp_path / f"{n}.pdf").read_bytes().startswith(b"%PDF")
    figs = plot_all(short_result.columns, short_result.metrics)
    unit = __import__("re").compile(r"\[[^\]]+\]")
    for name, fig in figs.items():
        main_axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
        for ax in main_axes:
            assert unit.search(ax.get_ylabel()), (name, ax.get_ylabel())
        assert any(unit.search(ax.get_xlabel()) for ax in main_axes), name
    err_axes = [ax for ax in figs["fig6_errors"].axes if ax.get_subplotspec() is not None]
    assert [ax.get_ylabel() for ax in err_axes] == ["x_e, y_e [m]", "phi_e [rad]"]   # m and rad apart


@pytest.mark.slow
def test_torque_figure_shows_the_limit(short_result):
    from wipcas.plots.figures import plot_all
    fig = plot_all(short_result.columns, {**short_result.metrics, "torque_limit_Nm": 12.5})["fig_torques"]
    ax = fig.axes[0]
    labels = [l.get_label() for l in ax.get_lines()]
    assert "tau_l" in labels and "tau_r" in labels
    levels = sorted({round(float(l.get_ydata()[0]), 6) for l in ax.get_lines()
                     if len(set(np.asarray(l.get_ydata(), dtype=float))) == 1})
    assert levels == [-12.5, 12.5]


@pytest.mark.slow
def test_sim_writes_the_requested_formats(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(scenario_text())
    out = tmp_path / "run"
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "svg,pdf"])
    assert rc == 0, err
    names = {p.name for p in out.iterdir()}
    assert "fig5_xy.svg" in names and "fig_torques.pdf" in names and "fig5_xy.png" not in names
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["files"]) == names - {"manifest.json"}


@pytest.mark.slow
def test_tiny_rk_step_stops_at_the_wall_clock_budget(tmp_path):
    """Issue 10: integrator = "rk", rk_step = 1e-9, max_wall_s = 5 ran for minutes (the budget
    was checked only between 1 s segments).  Now the budget holds inside the integration:
    exit 4, 'wall-clock budget' in the summary.  (The subprocess timeout only guards the suite.)"""
    cfg = tmp_path / "c.toml"
    cfg.write_text(scenario_text().replace("t_end = 0.05", 't_end = 1.0\nintegrator = "rk"\n'
                                           "rk_step = 1e-9").replace("max_wall_s = 20.0",
                                                                    "max_wall_s = 2.0"))
    r = subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg), "--out",
                        str(tmp_path / "run"), "--format", "none"], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == exitcodes.DIVERGED, (r.stdout, r.stderr)
    assert "wall-clock budget sim.max_wall_s = 2.0 s exceeded" in r.stdout
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["outcome"] == "diverged"


# --------------------------------------------------------------------------- other subcommands
@pytest.mark.parametrize("argv, words", [
    (["mc", "--n", "9" * 400], "--n = 9999"),
    (["mc", "--n", "1000001"], "<= 1000000"),
    (["roa", "--theta", "0:1:99999999", "--theta-dot", "0:0:1"], "at most 1000 per axis"),
])
def test_study_sizes_are_bounded(tmp_path, argv, words):
    """A study that would run forever is a usage error, before any run."""
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text())
    rc, _, err = run_cli([argv[0], "--config", str(cfg), "--out", str(tmp_path / "o"), *argv[1:]])
    assert rc == exitcodes.USAGE and words in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()
