"""The benchmark harness runs end to end with --quick and writes a well-formed JSON.
No timing assertions (the machine is shared; numbers are re-measured elsewhere)."""
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("scipy")


def s_ok(item):
    return "time" in item or item.get("status", "").startswith("skipped")


def test_peer_rhs_is_the_casadi_closed_loop():
    """The numba peer's right-hand side and diagnostics are generated from the CasADi SX
    closed loop: as plain Python they give CasADi's numbers bit for bit."""
    import math
    import numpy as np
    from benchmarks.peers.sx_python import python_source
    from wipcas.sim.closedloop import closed_loop, initial_state, pack, structure_of
    from wipcas.sim.scenario import Scenario
    sc = Scenario.paper("corrected")
    cl = closed_loop(structure_of(sc))
    ns = {"math": math}
    exec(python_source(cl.rhs_noisy, "rhs"), ns)
    exec(python_source(cl.diag, "diag"), ns)
    P, X0 = pack(sc), initial_state(sc)
    rng = np.random.default_rng(1)
    for _ in range(10):
        X = X0 + 0.2 * rng.standard_normal(X0.size)
        n = 0.01 * rng.standard_normal(7)
        t = float(rng.uniform(0, 20))
        out, d = np.empty(cl.nx), np.empty(cl.n_diag)
        ns["rhs"](t, X, P, n, out)
        ns["diag"](t, X, P, n, d)
        assert np.array_equal(out, np.array(cl.rhs_noisy(t, X, P, n)).ravel())
        assert np.array_equal(d, np.array(cl.diag(t, X, P, n)).ravel())


@pytest.mark.slow
def test_bench_harness_quick_with_numba_peer(tmp_path):
    """--quick --peer: the numba peer runs (its first compile takes ~40 s), follows wipcas's
    dopri5 to 1e-6 rad, and its prange batch equals its single runs."""
    pytest.importorskip("numba")
    out = tmp_path / "results.json"
    p = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--peer", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(out.read_text())
    peer = res["items"]["numba_peer"]
    assert peer["max_abs_dtheta_vs_wipcas_dopri5"] <= peer["tol"] == 1e-6
    assert peer["n_steps"] > 0 and 0 <= peer["theta_err"] < 1e-5
    pb = res["batch_numba_peer"]
    assert pb["batch_equals_single"] is True and pb["max_abs_dtheta_vs_wipcas_batch"] <= 1e-6
    assert res["summary"]["single_vs_numba_peer"] > 0 and res["summary"]["batch_vs_numba_peer"] > 0
    # the targets' ratios come from the interleaved rounds, each a ratio of one round's times
    il = peer["interleaved"]
    assert res["summary"]["ratios_from"].startswith("interleaved")
    assert res["summary"]["single_vs_numba_peer"] == il["peer_over_wipcas"]["median"]
    assert res["summary"]["batch_vs_numba_peer"] == il["batch_peer_over_wipcas"]["median"]
    assert len(il["peer_over_wipcas"]["samples"]) == il["single_rounds"] >= 1
    assert len(il["peer_over_wipcas_first_call"]["samples"]) == il["single_rounds"]


@pytest.mark.slow
def test_bench_harness_quick(tmp_path):
    out = tmp_path / "results.json"
    p = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(out.read_text())

    for key in ("machine", "config", "items", "agreement", "reference", "c", "batch", "mc",
                "summary", "targets"):
        assert key in res, key
    m = res["machine"]
    for key in ("cpu_model", "cores", "python", "numpy", "scipy", "casadi", "sympy", "date"):
        assert m.get(key) not in (None, ""), key
    assert res["config"]["quick"] is True

    # the baseline-vs-wipcas agreement check ran (and, since the run succeeded, passed)
    a = res["agreement"]
    assert a["checked"] is True and a["passed"] is True
    assert a["max_abs_dtheta_baseline_vs_wipcas"] <= a["tol"] == 1e-5

    items = res["items"]
    for key in ("baseline", "wipcas_rk", "wipcas_cvodes", "wipcas_rk_vm"):
        st = items[key]["time"]
        assert st["min"] <= st["median"] <= st["max"] and st["n"] >= 1
        assert items[key]["speedup_vs_baseline"] > 0
        assert 0 <= items[key]["theta_err"] < 1e-5, key         # against the tight reference
    assert items["baseline"]["speedup_vs_baseline"] == pytest.approx(1.0)
    assert items["wipcas_rk_vm"]["max_abs_diff_vs_compiled"] < 1e-12

    # C section: every entry is either timed or says why not
    for key in ("embedded_loop", "wip_plant", "controller_step"):
        v = res["c"][key]
        assert "time" in v or "status" in v, key

    # the embedded firmware loop (benchmarks/c/fw_loop.c on `make -C embedded gen` output) is
    # built and timed whenever the tools are there: 0.5 s at the firmware's dt, ending WIP_OK
    emb = res["c"]["embedded_loop"]
    if shutil.which("gcc") and shutil.which("make"):
        assert "status" not in emb, emb
        assert emb["exit_status"] == 0 and emb["status_name"] == "WIP_OK", emb
        assert emb["dt"] > 0 and emb["steps"] == round(0.5 / emb["dt"]), emb
        assert emb["time"]["n"] == 1 and emb["time"]["median"] > 0
        assert math.isfinite(emb["final_theta"]) and abs(emb["final_theta"]) < 1.0
        assert "embedded firmware API closed loop" in p.stdout
    else:
        assert emb["status"].startswith("not available")
    assert res["targets"]["c_loop_x_baseline"]["status"] == "n/a (--quick sizes)"

    for key in ("batch", "batch_dopri5"):
        b = res[key]
        assert b["N"] >= 1 and b["runs_per_s"]["median"] > 0
        assert b["batch_equals_single"]["bit_identical"] is True
        assert b["distinct_theta_at_2s"] == min(8, b["N"])       # the runs are different vehicles
        assert 0 <= b["theta_err"] < 1e-5 and b["x_baseline"] > 0
    assert res["batch"]["integrator"] == "rk" and res["batch_dopri5"]["integrator"] == "dopri5"

    # dopri5, full output + metrics: timed, accurate, with the parts it includes
    dp = items["wipcas_dopri5"]
    assert "compute_metrics" in dp["label"] and "33 diagnostic columns" in dp["label"]
    assert dp["compute_metrics_only"]["median"] > 0 and dp["simulate_only"]["median"] > 0
    assert s_ok(items["numba_peer"])                            # skipped in --quick, with why

    s = res["summary"]
    for k in ("single_run_speedup", "batch_runs_per_s", "mc_1000_wall_s", "baseline_theta_err",
              "wipcas_theta_err"):
        assert k in s, k
    assert s["baseline_theta_err"] == items["baseline"]["theta_err"]
    assert s["mc_1000_wall_s"] is not None or s["mc_1000_wall_s_reason"]
    for k in ("single_run_speedup", "single_vs_numba_peer", "cold_start_s", "batch_runs_per_s",
              "batch_vs_numba_peer", "mc_1000_wall_s", "printed_fall_time_err_ms", "c_loop_x_baseline",
              "controller_step_x_baseline"):
        assert "status" in res["targets"][k]
    assert s["wipcas_theta_err"] == dp["theta_err"] and s["rk_theta_err"] == items["wipcas_rk"]["theta_err"]
    assert "baseline" in p.stdout and "targets:" in p.stdout
    check_sil_section(res)


def check_sil_section(res):
    """Section 7: the firmware in the loop against the model of the same run, with accuracy."""
    sil = res["sil"]
    its = sil["items"]
    for key in ("model", "firmware_single", "firmware_double", "firmware_single_study_row",
                "wip_sil_run_only_single"):
        st = its[key]["time"]
        assert 0 < st["min"] <= st["median"] <= st["max"], key
        assert its[key]["x_model"] == pytest.approx(st["median"] / its["model"]["time"]["median"])
    assert its["model"]["x_model"] == pytest.approx(1.0)
    assert "compile excluded" in sil["what"] and sil["samples"] == round(res["config"]["t_end"] / 1e-3)
    for key in ("model", "firmware_single", "firmware_double"):
        assert its[key]["outcome"] in ("settled", "completed"), key
    assert its["firmware_single"]["n_status"] == its["firmware_double"]["n_status"] == 0
    # float32 is not the double build but close; the double build is simulate_discrete exactly
    assert 0 < sil["float_vs_double"]["max_abs_dtheta_rad"] < 1e-4
    dd = sil["double_vs_simulate_discrete"]
    assert dd["bit_for_bit"] is True and dd["max_abs_dx"] == 0 and dd["max_abs_dtau"] == 0
    assert 0 < its["firmware_single"]["theta_err"] < 1e-3     # the sampled loop vs the continuous one
    s = res["summary"]
    assert s["firmware_run_x_model"] == its["firmware_single_study_row"]["x_model"]
    assert s["firmware_double_vs_discrete_max_dx"] == 0


def test_interleaved_rounds_rotate_the_order():
    """The rounds go through every order of the contenders, so each leads a round and each
    runs right after every other (a run after the baseline pays for the caches the baseline
    filled)."""
    from benchmarks.run import interleaved, round_ratios
    calls = []
    fns = {k: (lambda k=k: calls.append(k)) for k in ("baseline", "wipcas", "peer")}
    ts = interleaved(fns, 12)["first"]
    rounds = [tuple(calls[3 + 3 * i: 6 + 3 * i]) for i in range(12)]   # after the warm-ups
    assert all(sorted(r) == sorted(fns) for r in rounds)
    assert len(set(rounds)) == 6 and all(rounds.count(r) == 2 for r in rounds)
    after = {(r[i], r[i + 1]) for r in rounds for i in range(2)}
    assert {("peer", "wipcas"), ("baseline", "wipcas"), ("wipcas", "baseline")} <= after
    assert all(len(v) == 12 for v in ts.values())
    assert len(round_ratios(ts, "baseline", "wipcas")) == 12


def test_interleaved_warm_turns_time_the_calls_after_the_first():
    """With reps, a turn is 1 + reps calls of one contender back to back: "first" times the
    first call, "warm" the median of the rest (a contender whose first call of a turn is
    slow, as after another contender's run, shows it in "first" only)."""
    from benchmarks.run import interleaved
    calls = []
    state = {"last": None}

    def make(k, cold, warm):
        def f():
            time.sleep(cold if state["last"] != k else warm)
            state["last"] = k
            calls.append(k)
        return f
    fns = {"a": make("a", 0.004, 0.0), "b": make("b", 0.0, 0.0)}
    out = interleaved(fns, 4, reps=3)
    turns = calls[2:]
    assert len(turns) == 4 * 2 * 4
    blocks = [turns[i:i + 4] for i in range(0, len(turns), 4)]
    assert all(len(set(b)) == 1 for b in blocks)          # each turn is one contender's
    assert all(len(v) == 4 for d in out.values() for v in d.values())
    # "a" is slow on a call right after "b": every turn's first call but where a round
    # ends with "a" and the next begins with it (once in these four rounds)
    assert sum(x >= 0.004 for x in out["first"]["a"]) == 3 and max(out["warm"]["a"]) < 0.004
    assert interleaved(fns, 2)["warm"] == {"a": [], "b": []}
