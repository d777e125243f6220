"""Benchmark harness: baseline (NumPy + SciPy) vs wipcas vs generated C.

    python -m benchmarks.run [--repeats 5] [--batch 1000] [--quick] [--out benchmarks/results.json]

Sections (see the table printed at the end, ``results.json`` and ``benchmarks/README.md``):
  1 reference     cvodes rtol 1e-10 atol 1e-12 (wipcas simulate); every path's accuracy is
                  max |theta - theta_ref| on the output grid
  2 baseline      hand-written NumPy closed loop + solve_ivp RK45 (benchmarks/baseline.py);
                  must reproduce wipcas (max |dtheta| <= 1e-5 rad, asserted)
  3 wipcas        simulate(): rk (compiled, named: dopri5 is the default) warm; cold (new
                  process, empty cache: graph + C generation + compile + run) and cached (new
                  process, library on disk); cvodes (rtol 1e-6); the same rk loop on CasADi's VM
  4 C             the loop of embedded/host/wip_sim.c (benchmarks/c/fw_loop.c, no I/O) on the
                  firmware `make -C embedded gen` writes into benchmarks/build/; micro-benchmarks
  5 batch         N paper scenarios with +-20 % mismatch of the true vehicle, states and
                  metrics, simulate_batch(workers=2); each sampled batch run == its single run
  6 mc            `wipcas mc --n 1000` on scenarios/robust.toml as a whole process
  7 sil           the firmware in the loop (issue 17; benchmarks/sil.py has the longer
                  measurements): cost per run against `model` in this run (warm, compile
                  excluded; one cold run in a new process, compile included), with the
                  accuracy: float32 vs double firmware max |dtheta|, double firmware vs
                  simulate_discrete max |dx| (0 = bit for bit)
Every warm item: warm-up, then >= --repeats runs; min / median / max; ratios are baseline
median / item median from this same run.  ``summary`` holds the headline figures.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import itertools
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

import casadi as ca
import numpy as np
import scipy
import sympy

from benchmarks import baseline as B
from benchmarks import compiled as C
from wipcas.sim.closedloop import closed_loop, initial_state, pack, structure_of
from wipcas.sim.run import simulate
from wipcas.sim.scenario import Scenario, SimOptions

AGREEMENT_TOL = 1e-5  # rad, max |theta_baseline - theta_wipcas|
# issue 18 targets: (goal, stretch, "higher"/"lower" is better); ratios are measured in this run
#: seconds of the baseline run on the machine where issue 18 set its targets (its table:
#: 103-152 ms); the C items' issue-8 goals are scaled by it (ratios, as every target)
BASELINE_REF_S = 0.120
TARGETS = {
    "single_run_speedup": (60.0, None, "higher"),      # dopri5 full output + metrics, x the baseline
    "single_vs_numba_peer": (1.0, None, "higher"),     # numba peer median / wipcas median, same outputs
    "cold_start_s": (10.0, None, "lower"),             # dopri5: new process, empty cache
    "batch_runs_per_s": (1500.0, None, "higher"),      # dopri5, 2 threads, with metrics
    "batch_vs_numba_peer": (1.0, None, "higher"),      # wipcas runs/s / numba prange runs/s
    "batch_metrics_only_runs_per_s": (1500.0, None, "higher"),   # dopri5, 2 threads, summaries=True
    "mc_1000_wall_s": (2.0, None, "lower"),            # wipcas mc --n 1000, robust.toml as shipped
    "printed_fall_time_err_ms": (1.0, None, "lower"),  # dopri5 vs cvodes rtol 1e-10
    # issue 8's absolute goals (20 ms, 500 ns) as ratios to this run's baseline: scaled by
    # BASELINE_REF_S, the baseline's time when issue 18 set its targets (103-152 ms there)
    "c_loop_x_baseline": (BASELINE_REF_S / 20e-3, None, "higher"),     # baseline s / loop s
    "controller_step_x_baseline": (BASELINE_REF_S / 1580 / 500e-9, None, "higher"),  # per rhs eval
}
#: |theta_compiled - theta_vm| allowed between dopri5 and its VM twin (same steps)
VM_TWIN_TOL = 1e-10
#: |theta_peer - theta_wipcas| allowed (both dopri5 at rtol 1e-6 with SciPy's control)
PEER_TOL = 1e-6
REF_TOL = {"rtol": 1e-10, "atol": 1e-12}
C_DIR = Path(__file__).resolve().parent / "c"


# ----------------------------------------------------------------------------- helpers
def stats(samples, unit="s"):
    return {"min": min(samples), "median": statistics.median(samples), "max": max(samples),
            "n": len(samples), "unit": unit, "samples": list(samples)}


def timed(fn, repeats, warmup=1):
    out = None
    for _ in range(warmup):
        out = fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return stats(ts), out


def machine_info():
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    gcc = shutil.which("gcc")
    gcc_v = subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if gcc else None
    return {"cpu_model": cpu, "cores": os.cpu_count(), "load_avg_at_start": load,
            "platform": platform.platform(), "python": sys.version.split()[0],
            "numpy": np.__version__, "scipy": scipy.__version__, "casadi": ca.__version__,
            "sympy": sympy.__version__, "gcc": gcc_v,
            "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            "note": "shared machine: other jobs may run concurrently; numbers are noisy"}


QUICK = False


def target(key, value, reason=None):
    """{goal, value, ratio (value against goal, > 1 = better than the goal), status}."""
    goal, stretch, better = TARGETS[key]
    out = {"goal": f"{'>=' if better == 'higher' else '<='} {goal:g}", "value": value}
    if QUICK:
        out["status"] = "n/a (--quick sizes)"
        return out
    if value is None:
        out["status"] = "not available" + (f": {reason}" if reason else "")
        return out
    ratio = value / goal if better == "higher" else goal / value
    out["ratio"] = ratio
    met = ratio >= 1.0
    st = "met" if met else "missed"
    if met and stretch is not None:
        st += " (stretch " + ("met" if (value >= stretch if better == "higher" else value <= stretch)
                              else "missed") + f", {stretch:g})"
    out["status"] = st
    return out


_T0 = time.perf_counter()


def log(msg):
    print(f"{time.perf_counter() - _T0:7.1f}s {msg}", flush=True)


def theta_err(theta, ref):
    return float(np.max(np.abs(np.asarray(theta) - ref)))


COLD_CODE = """
import sys, time, json
t0 = time.perf_counter()
import dataclasses
from wipcas.sim.scenario import Scenario, SimOptions
from wipcas.sim.closedloop import closed_loop, structure_of
from wipcas.sim import integrators
from wipcas.sim.run import simulate
from wipcas.sim.metrics import compute_metrics
integrator, t_end = sys.argv[1], float(sys.argv[2])
sc = Scenario.paper("corrected")
sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=t_end, integrator=integrator))
t1 = time.perf_counter()
cl = closed_loop(structure_of(sc)); cl.rhs_noisy; cl.diag
t2 = time.perf_counter()
integrators.driver(integrator).prepare(cl, False)   # generate C + compile (or load) + load
t3 = time.perf_counter()
r = simulate(sc)
m = compute_metrics(r)
t4 = time.perf_counter()
print(json.dumps({"total_s": t4 - t0, "import_s": t1 - t0, "build_graph_s": t2 - t1,
                  "compile_or_load_s": t3 - t2, "first_run_s": t4 - t3,
                  "message": r.message, "outcome": m["outcome"],
                  "theta": [float(v) for v in r.columns["theta"]]}))
"""


def cold_runs(args, cache_dir, integrator, th_ref):
    """Cold (empty cache) and cached (library on disk) first runs in new processes."""
    out = {}
    env = dict(os.environ, WIPCAS_CACHE_DIR=str(cache_dir))
    shutil.rmtree(cache_dir, ignore_errors=True)
    extra = [integrator, "0.5" if args.quick else "20.0"]
    for label in ("cold", "cached"):
        p = subprocess.run([sys.executable, "-c", COLD_CODE, *extra], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=900)
        if p.returncode != 0:
            out[label] = {"status": "failed", "error": p.stderr[-800:]}
            continue
        out[label] = json.loads(p.stdout.strip().splitlines()[-1])
        th = out[label].pop("theta")
        out[label]["theta_err"] = theta_err(th, th_ref) if len(th) == len(th_ref) else None
    shutil.rmtree(cache_dir, ignore_errors=True)
    what = ("the rk chunk library" if integrator == "rk" else "the dopri5 library (rhs, diag "
            "and the C driver)")
    out["label_cold"] = (f"{integrator}: new process, empty cache: import + build the CasADi "
                         f"graph + generate C of {what} + cc -O3 + load + first simulate() "
                         "+ compute_metrics")
    out["label_cached"] = (f"{integrator}: new process, compiled library on disk: import + "
                           "build the graph + load + first simulate() + compute_metrics")
    return out


def section_wipcas(sc, args, res):
    opts = sc.sim
    X0 = initial_state(sc)
    items = res["items"]

    # --- 1. tight reference ------------------------------------------------------
    log("[1] reference: cvodes rtol 1e-10 atol 1e-12 ...")
    sc_ref = dataclasses.replace(sc, sim=dataclasses.replace(opts, integrator="cvodes", **REF_TOL))
    ref = simulate(sc_ref)
    if ref.message != "completed":
        raise RuntimeError(f"reference run did not complete: {ref.message}")
    th_ref = ref.columns["theta"]
    res["reference"] = {"label": "wipcas simulate(), cvodes rtol 1e-10 atol 1e-12 (Adams, compiled rhs)",
                        "wall_s": ref.wall_time_s}

    # --- 2. baseline -------------------------------------------------------------
    t0 = time.perf_counter()
    sub = B.lambdify_subsystems()
    setup_s = time.perf_counter() - t0
    cfg = B.BaselineConfig(p_true=tuple(sc.vehicle.as_vector()),
                           p_nominal=tuple(sc.controller.nominal.as_vector()),
                           **{k: getattr(sc.controller.gains, k) for k in
                              ("c", "k1", "k2", "k4", "lambda1", "lambda2", "lambda3", "gamma1",
                               "gamma2", "gamma5", "gamma6", "rho", "c_v")})
    tk = dict(sc.trajectory.keys)
    assert sc.trajectory.kind.value == "circle"
    cfg = dataclasses.replace(cfg, radius=tk["radius"], omega_ref=tk["omega"])
    loop = B.BaselineClosedLoop(cfg, sub)
    # pointwise check of the right-hand side against the wipcas closed loop
    cl = closed_loop(structure_of(sc))
    P = pack(sc)
    rng = np.random.default_rng(0)
    rhs_err = 0.0
    for _ in range(50):
        X = X0 + 0.1 * rng.standard_normal(X0.size)
        t = float(rng.uniform(0, opts.t_end))
        a, b = loop.rhs(t, X), np.array(cl.rhs(t, X, P)).ravel()
        rhs_err = max(rhs_err, float(np.max(np.abs(a - b) / (1 + np.abs(b)))))

    log("[2] baseline (NumPy + solve_ivp RK45) ...")
    res["_fn_baseline"] = lambda: B.simulate(loop, X0, opts.t_end, opts.dt_out, 1e-6, 1e-8)
    st_base, (tb, Xb, binfo) = timed(res["_fn_baseline"], args.repeats)
    items["baseline"] = {
        "label": "baseline NumPy + scipy solve_ivp RK45 (rtol 1e-6, atol 1e-8), warm",
        "time": st_base, "nfev": binfo["nfev"], "theta_err": theta_err(Xb[:, 3], th_ref),
        "setup_s_sympy_derive_and_lambdify": setup_s,
        "note": "setup (SymPy derivation + lambdify) not timed; rhs evaluations per run = nfev"}

    # --- 3. wipcas paths -----------------------------------------------------------
    log("[3] wipcas simulate(), rk (compiled) ...")
    st_rk, r = timed(lambda: simulate(sc), args.repeats)
    if r.message != "completed":
        raise RuntimeError(f"wipcas simulate did not complete: {r.message}")
    items["wipcas_rk"] = {
        "label": f"wipcas simulate() rk {opts.rk_step * 1e3:g} ms compiled, warm, full output",
        "time": st_rk, "theta_err": theta_err(r.columns["theta"], th_ref),
        "note": "states + 33 diagnostic columns; the compiled library is loaded (cached)"}
    if tb.shape != r.t.shape or np.max(np.abs(tb - r.t)) > 1e-9:
        raise AssertionError("baseline and wipcas output grids differ")
    dth = float(np.max(np.abs(Xb[:, 3] - r.columns["theta"])))
    res["agreement"] = {
        "max_abs_dtheta_baseline_vs_wipcas": dth, "tol": AGREEMENT_TOL,
        "passed": dth <= AGREEMENT_TOL, "checked": True,
        "rhs_max_rel_err_vs_closedloop_rhs": rhs_err,
        "tight_reference": res["reference"]["label"],
        "baseline_vs_tight_max_abs_dtheta": items["baseline"]["theta_err"],
        "wipcas_vs_tight_max_abs_dtheta": items["wipcas_rk"]["theta_err"]}
    log(f"    max |dtheta| baseline vs wipcas = {dth:.3g} rad (tol {AGREEMENT_TOL:g})")
    assert dth <= AGREEMENT_TOL, (
        f"baseline does not reproduce wipcas: max |dtheta| = {dth:.3g} > {AGREEMENT_TOL:g}")

    log("[3b] wipcas simulate(), cvodes rtol 1e-6 ...")
    sc_cv = dataclasses.replace(sc, sim=dataclasses.replace(opts, integrator="cvodes"))
    st_cv, rc = timed(lambda: simulate(sc_cv), args.repeats)
    items["wipcas_cvodes"] = {
        "label": "wipcas simulate() cvodes Adams rtol 1e-6 atol 1e-8, compiled rhs, warm",
        "time": st_cv, "theta_err": theta_err(rc.columns["theta"], th_ref)}

    log("[3c] wipcas simulate(vm=True): the rk loop on CasADi's virtual machine ...")
    st_vm, rv = timed(lambda: simulate(sc, vm=True), max(1, min(3, args.repeats)))
    items["wipcas_rk_vm"] = {
        "label": "wipcas simulate(vm=True): same rk loop on CasADi's VM (no C compiler), warm",
        "time": st_vm, "theta_err": theta_err(rv.columns["theta"], th_ref),
        "max_abs_diff_vs_compiled": float(np.max(np.abs(rv.columns["theta"] - r.columns["theta"])))}

    if args.quick:
        res["cold"] = {"skipped": "--quick"}
    else:
        log("[3d] cold and cached first runs (new processes) ...")
        cache = Path(__file__).resolve().parent / "build" / "cold_cache"
        res["cold"] = cold_runs(args, cache, "rk", th_ref)
        res["cold_dopri5"] = cold_runs(args, cache, "dopri5", th_ref)
    section_dopri5(sc, args, res, th_ref)
    return X0


def section_dopri5(sc, args, res, th_ref):
    """dopri5 warm (full output + metrics), its VM twin, and the printed scenario's fall."""
    from wipcas.sim.metrics import compute_metrics
    items = res["items"]
    opts = sc.sim
    n = max(args.repeats, 10) if not args.quick else 1

    def warm(integrator):
        """(scenario, simulate() + compute_metrics) of ``sc`` on ``integrator``, its library
        compiled or loaded outside the timing; the run must settle or complete."""
        sc_i = dataclasses.replace(sc, sim=dataclasses.replace(opts, integrator=integrator))
        simulate(sc_i)

        def full():
            r = simulate(sc_i)
            return r, compute_metrics(r)
        return sc_i, full

    def checked(integrator, m):
        if m["outcome"] not in ("settled", "completed"):
            raise RuntimeError(f"{integrator} paper run: {m['message']}")

    log("[3e] wipcas simulate(), dopri5 (compiled) + compute_metrics ...")
    sc_dp, full = warm("dopri5")
    res["_fn_dopri5"] = full
    st, (r, m) = timed(full, n)
    st_sim, _ = timed(lambda: simulate(sc_dp), n)
    st_m, _ = timed(lambda: compute_metrics(r), n)
    checked("dopri5", m)
    items["wipcas_dopri5"] = {
        "label": (f"wipcas simulate() dopri5 (rtol {opts.rtol:g}, atol {opts.atol:g}) compiled, "
                  "warm, full output: 7 states + 33 diagnostic columns on the 10 ms grid + "
                  "compute_metrics"),
        "time": st, "theta_err": theta_err(r.columns["theta"], th_ref),
        "simulate_only": st_sim, "compute_metrics_only": st_m,
        "note": "the compiled dopri5 library is loaded (warm-up run outside the timing)"}
    res["_dopri5_single"], res["_th_ref"] = r, th_ref
    # the other pair of the same compiled driver (robust.toml's integrator), on this scenario
    st43, (r43, m43) = timed(warm("rk43")[1], n)
    checked("rk43", m43)
    items["wipcas_rk43"] = {
        "label": (f"wipcas simulate() rk43 (adaptive RK4(3), rtol {opts.rtol:g}, atol "
                  f"{opts.atol:g}) compiled, warm, the same outputs + compute_metrics"),
        "time": st43, "theta_err": theta_err(r43.columns["theta"], th_ref),
        "note": "dopri5's compiled driver with the RK4(3) pair (robust.toml's integrator)"}
    if not args.quick:
        log("[3f] dopri5 on the VM twin (no C compiler) ...")
        st_vm, rv = timed(lambda: simulate(sc_dp, vm=True), 1)
        diff = float(np.max(np.abs(rv.states - r.states)))
        items["wipcas_dopri5_vm"] = {
            "label": "wipcas simulate(vm=True): the same dopri5 algorithm in Python over CasADi's "
                     "VM (no C compiler), warm, states + diagnostics",
            "time": st_vm, "theta_err": theta_err(rv.columns["theta"], th_ref),
            "max_abs_state_diff_vs_compiled": diff, "tol": VM_TWIN_TOL}
        if not diff <= VM_TWIN_TOL:
            raise AssertionError(f"dopri5 compiled vs VM twin: max |dX| = {diff:.3g} > {VM_TWIN_TOL:g}")
        res["printed_fall"] = printed_fall()
    else:
        res["printed_fall"] = {"skipped": "--quick"}


def printed_fall():
    """Fall time of scenarios/paper_printed.toml: dopri5 (rtol 1e-6) vs cvodes rtol 1e-10."""
    from wipcas.io.config import load_scenario
    log("[3g] printed scenario: fall time dopri5 vs cvodes rtol 1e-10 ...")
    sc = load_scenario(ROOT / "scenarios" / "paper_printed.toml")
    out = {"label": "scenarios/paper_printed.toml fall time: dopri5 (rtol 1e-6, atol 1e-8, fall "
                    "located on the dense output) vs cvodes rtol 1e-10 atol 1e-12 (interpolated "
                    "on the 10 ms grid)"}
    try:
        ref = simulate(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, integrator="cvodes",
                                                                       **REF_TOL)))
        dp = simulate(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, integrator="dopri5",
                                                                      rtol=1e-6, atol=1e-8)))
    except Exception as err:      # reported, never hidden
        out["status"] = f"not available: {type(err).__name__}: {err}"
        return out
    out.update(t_fall_ref=ref.t_fall, t_fall_dopri5=dp.t_fall, message_dopri5=dp.message)
    if ref.t_fall is not None and dp.t_fall is not None:
        out["err_ms"] = abs(dp.t_fall - ref.t_fall) * 1e3
    return out


def batch_scenarios(sc, N, integrator):
    """The N batch scenarios: true vehicle +-20 % uniform on the 9 physical parameters."""
    rng = np.random.default_rng(20150101)
    names = [k for k in sc.vehicle.as_dict() if k != "g"]       # gravity is not uncertain
    sim = dataclasses.replace(sc.sim, integrator=integrator)
    scs = []
    for i in range(N):
        v = sc.vehicle.replace(**{k: sc.vehicle.as_dict()[k] * rng.uniform(0.8, 1.2) for k in names})
        scs.append(dataclasses.replace(sc, vehicle=v, name=f"batch_{i}", sim=sim))
    return scs


def section_batch(sc, args, res, integrator="rk"):
    from wipcas.sim.run import simulate_batch
    from wipcas.sim.metrics import compute_metrics
    N = args.batch
    scs = batch_scenarios(sc, N, integrator)
    simulate_batch(scs[:4], workers=2)                            # warm-up (library loaded)
    what = ("rk 10 ms compiled (CasADi thread map over 2 threads, lock-step blocks)"
            if integrator == "rk" else
            f"dopri5 compiled (rtol {sc.sim.rtol:g}; whole runs on 2 pthreads in the library, "
            "up to four at a time per thread as lanes of the rhs's lane-wise twin)")
    out = {"label": f"batch: {N} paper runs, true vehicle +-20 % uniform on the 9 physical "
                    f"parameters (seed 20150101, controller keeps the nominal), {what}, "
                    "states + diagnostics + compute_metrics per run, simulate_batch(workers=2)",
           "N": N, "integrator": integrator}
    def full_batch():
        rs = simulate_batch(scs, workers=2)
        return rs, [compute_metrics(x) for x in rs]
    out["_fn"] = full_batch
    samples = []
    for _ in range(max(1, min(3, args.repeats))):
        t0 = time.perf_counter()
        rs, ms = full_batch()
        samples.append(N / (time.perf_counter() - t0))
    out["runs_per_s"] = stats(samples, "runs/s")
    out["outcomes"] = {k: sum(m["outcome"] == k for m in ms) for k in ("settled", "completed", "fell", "diverged")}
    # the broken benchmark's lesson: check batch runs against single runs
    rng = np.random.default_rng(7)
    idx = sorted(set(int(i) for i in rng.integers(0, N, 5)))
    same = all(np.array_equal(rs[i].columns[k], simulate(scs[i]).columns[k], equal_nan=True)
               for i in idx for k in rs[i].columns)
    out["batch_equals_single"] = {"checked_runs": idx, "columns": "all", "bit_identical": bool(same)}
    if not same:
        raise AssertionError(f"a {integrator} batch run differs from its single run")
    out["distinct_theta_at_2s"] = len({float(x.columns["theta"][min(200, len(x.t) - 1)]) for x in rs[:8]})
    if integrator == "dopri5":
        # the same batch without columns: simulate_batch(summaries=True), the C pass reduces
        # the rows for the metrics (what wipcas mc runs); checked against the full batch
        simulate_batch(scs[:4], workers=2, summaries=True)
        lsamples = []
        for _ in range(max(1, min(3, args.repeats))):
            t0 = time.perf_counter()
            ss = simulate_batch(scs, workers=2, summaries=True)
            mls = [x.metrics for x in ss]
            lsamples.append(N / (time.perf_counter() - t0))
        strip = lambda m: {k: v for k, v in m.items() if k != "wall_time_s"}   # noqa: E731
        same_m = all(strip(a) == strip(b) for a, b in zip(mls, ms))
        if not same_m:
            raise AssertionError("a dopri5 summaries-batch run's metrics differ from its full run's")
        out["metrics_only"] = {
            "label": (f"batch: the same {N} runs, dopri5, metrics only (simulate_batch(workers=2, "
                      "summaries=True): no grid columns written, the C pass reduces the rows for "
                      "the metrics; what wipcas mc runs)"),
            "runs_per_s": stats(lsamples, "runs/s"),
            "metrics_equal_full_batch": {"runs": N, "equal": bool(same_m)}}
    # accuracy of one batch run (the first sampled) against its own tight reference
    s0 = scs[idx[0]]
    ref = simulate(dataclasses.replace(s0, sim=dataclasses.replace(s0.sim, integrator="cvodes", **REF_TOL)))
    out["theta_err_run"] = idx[0]
    out["theta_err"] = theta_err(rs[idx[0]].columns["theta"], ref.columns["theta"])
    out["_ref_theta"] = ref.columns["theta"]
    out["_results"] = rs            # for the peer's check (dropped before writing)
    return out


def section_peer(sc, args, res):
    """The numba peer (benchmarks/peers/numba_dp5.py): single run and prange batch."""
    try:
        import numba
        from benchmarks.peers.numba_dp5 import Peer
    except ImportError as err:
        return {"status": f"not available: {err} (numba is in the bench extra)"}
    from wipcas.sim.metrics import compute_metrics  # noqa: F401
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    cl = closed_loop(structure_of(sc))
    t0 = time.perf_counter()
    peer = Peer(cl)
    gen_s = time.perf_counter() - t0
    o = sc.sim
    tg = np.arange(int(round(o.t_end / o.dt_out)) + 1) * o.dt_out
    P = np.ascontiguousarray(pack(sc), dtype=float)
    X0 = np.ascontiguousarray(initial_state(sc), dtype=float)
    log("[7] numba peer: compile (or load numba's cache) ...")
    peer.run(P, X0, tg, o.rtol, o.atol)
    reps = max(args.repeats, 10) if not args.quick else 1
    st, (X, D, info) = timed(lambda: peer.run(P, X0, tg, o.rtol, o.atol), reps)
    r = res["_dopri5_single"]
    th_ref = res["_th_ref"]
    dth = float(np.max(np.abs(X[:, 3] - r.columns["theta"])))
    out = {"label": (f"numba peer: @njit DP5 (SciPy RK45 control, rtol {o.rtol:g}, atol {o.atol:g}), "
                     "dense output on the 10 ms grid, rhs + diag generated from wipcas's CasADi SX "
                     "closed loop, warm, full output: 7 states + 33 diagnostic columns + metric "
                     "summaries (max |theta|, peak torques, last unsettled row) in the loop"),
           "time": st, "theta_err": theta_err(X[:, 3], th_ref),
           "max_abs_dtheta_vs_wipcas_dopri5": dth, "tol": PEER_TOL,
           "n_steps": int(info[1]), "n_rhs": int(info[2]), "n_rejected": int(info[3]),
           "first_call_s": peer.compile_s, "generate_and_import_s": gen_s,
           "numba": numba.__version__, "threads": numba.get_num_threads(),
           "module": str(peer.path.relative_to(ROOT))}
    if not dth <= PEER_TOL:
        raise AssertionError(f"numba peer vs wipcas dopri5: max |dtheta| = {dth:.3g} > {PEER_TOL:g}")
    # prange batch over the dopri5 batch's parameter vectors
    b = res["batch_dopri5"]
    scs = batch_scenarios(sc, args.batch, "dopri5")
    Ps = np.ascontiguousarray(np.stack([pack(x) for x in scs]), dtype=float)
    peer.batch(Ps[:2], X0, tg, o.rtol, o.atol)                       # compile / warm-up
    samples = []
    for _ in range(max(1, min(3, args.repeats))):
        t0 = time.perf_counter()
        XB, DB, IB = peer.batch(Ps, X0, tg, o.rtol, o.atol)
        samples.append(len(scs) / (time.perf_counter() - t0))
    rs = b["_results"]
    k = b["theta_err_run"]
    same = all(np.array_equal(XB[i], peer.run(Ps[i], X0, tg, o.rtol, o.atol)[0]) for i in b["batch_equals_single"]["checked_runs"])
    dthb = max(float(np.max(np.abs(XB[i, :len(x.t), 3] - x.columns["theta"]))) for i, x in enumerate(rs))
    out["batch"] = {"label": (f"numba peer prange batch: the same {len(scs)} parameter sets, "
                              f"{numba.get_num_threads()} threads, states + diagnostics + metric summaries"),
                    "runs_per_s": stats(samples, "runs/s"), "batch_equals_single": bool(same),
                    "max_abs_dtheta_vs_wipcas_batch": dthb, "theta_err_run": k,
                    "theta_err": theta_err(XB[k, :, 3], b["_ref_theta"])}
    if not same:
        raise AssertionError("a numba peer batch run differs from its single run")
    if not dthb <= PEER_TOL:
        raise AssertionError(f"numba peer batch vs wipcas batch: max |dtheta| = {dthb:.3g}")
    # the ratios, interleaved: this machine's speed drifts by up to 2x within minutes, so the
    # items above (timed a minute apart) give ratios that track the drift; one round times
    # each contender once, back to back, and a round's ratio cancels the drift
    log("[7b] interleaved rounds: baseline, wipcas dopri5, numba peer (single); batches ...")
    rounds = 12 if not args.quick else 1         # each of the 6 orders twice
    reps = WARM_REPS if not args.quick else 1
    single = {"baseline": res["_fn_baseline"], "wipcas": res["_fn_dopri5"],
              "peer": lambda: peer.run(P, X0, tg, o.rtol, o.atol)}
    t1 = interleaved(single, rounds, reps)
    batch = {"wipcas": b["_fn"], "peer": lambda: peer.batch(Ps, X0, tg, o.rtol, o.atol)}
    t2 = interleaved(batch, 4 if not args.quick else 1)["first"]
    warm, first = t1["warm"], t1["first"]
    out["interleaved"] = {
        "label": (f"interleaved rounds (each contender takes one turn per round, in every "
                  f"order in turn; the ratio of one round's times, median over rounds): single "
                  f"run as in the items above, warm = the median of {reps} calls after the "
                  "turn's first (the targets' source), first = the turn's first call, right "
                  "after another contender (caches full of its data); the full batch (wipcas "
                  "with compute_metrics per run), one call per turn"),
        "single_rounds": rounds, "warm_calls_per_turn": reps, "batch_rounds": len(t2["wipcas"]),
        "baseline_over_wipcas": stats(round_ratios(warm, "baseline", "wipcas"), "x"),
        "peer_over_wipcas": stats(round_ratios(warm, "peer", "wipcas"), "x"),
        "baseline_over_wipcas_first_call": stats(round_ratios(first, "baseline", "wipcas"), "x"),
        "peer_over_wipcas_first_call": stats(round_ratios(first, "peer", "wipcas"), "x"),
        "wipcas_ms": stats([x * 1e3 for x in warm["wipcas"]], "ms"),
        "wipcas_first_call_ms": stats([x * 1e3 for x in first["wipcas"]], "ms"),
        "peer_ms": stats([x * 1e3 for x in warm["peer"]], "ms"),
        "peer_first_call_ms": stats([x * 1e3 for x in first["peer"]], "ms"),
        "batch_peer_over_wipcas": stats(round_ratios(t2, "peer", "wipcas"), "x")}
    return out


#: timed warm calls per contender's turn in the single-run interleaved rounds
WARM_REPS = 5


def interleaved(fns: dict, rounds: int, reps: int = 0) -> dict:
    """``{"first": {name: [s per round]}, "warm": {name: [s per round]}}``: each callable is
    called once untimed before the rounds; in round i the callables take their turns in the
    i-th permutation of their order (cyclically), so that no contender always runs right after
    the same one.  A turn is 1 + ``reps`` calls back to back: "first" is the time of its first
    call (which finds the caches full of the previous contender's data: a run after the
    baseline pays for that), "warm" the median of the other ``reps`` (empty lists when
    ``reps`` is 0).  Both are per round, so a ratio of one round's times cancels the drift
    of this machine's speed."""
    for f in fns.values():
        f()
    orders = list(itertools.permutations(fns))
    first = {k: [] for k in fns}
    warm = {k: [] for k in fns}
    for i in range(rounds):
        for k in orders[i % len(orders)]:
            t0 = time.perf_counter()
            fns[k]()
            first[k].append(time.perf_counter() - t0)
            if reps:
                ts = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    fns[k]()
                    ts.append(time.perf_counter() - t0)
                warm[k].append(statistics.median(ts))
    return {"first": first, "warm": warm}


def round_ratios(ts: dict, num: str, den: str) -> list:
    """Per round, time of ``num`` / time of ``den`` (how many times faster ``den`` is)."""
    return [a / b for a, b in zip(ts[num], ts[den])]


#: the rows of section 6 (results key -> integrator); the target is read from the row of the
#: integrator robust.toml names (``shipped``), the others switch that one line
MC_ROWS = {"mc": "rk", "mc_dopri5": "dopri5", "mc_rk43": "rk43"}
#: the one ``integrator = "..."`` line of scenarios/robust.toml (with its comment, if any)
ROBUST_INTEGRATOR_LINE = re.compile(r'^integrator = "([a-z0-9]+)"[^\n]*$', re.M)


def section_mc(args, integrator="rk"):
    if args.quick:
        return {"skipped": "--quick"}
    cfg = ROOT / "scenarios" / "robust.toml"
    try:
        import wipcas.cli.commands.mc  # noqa: F401  (is the subcommand there?)
    except ImportError as err:
        return {"status": "not available", "reason": f"wipcas mc is not in this checkout ({err})"}
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        text = cfg.read_text()
        found = ROBUST_INTEGRATOR_LINE.findall(text)
        if len(found) != 1:
            return {"status": "not available",
                    "reason": "scenarios/robust.toml has no single line 'integrator = \"...\"' "
                              f"to switch (found {len(found)})"}
        shipped = found[0]
        if integrator != shipped:
            # rk's own option: rk_step keeps its default (10 ms) unless the file gives one
            cfg = Path(tmp) / f"robust_{integrator}.toml"
            cfg.write_text(ROBUST_INTEGRATOR_LINE.sub(f'integrator = "{integrator}"', text))

        def cmd(n, out):
            return [sys.executable, "-m", "wipcas", "mc", "--config", str(cfg), "--n", str(n),
                    "--seed", "0", "--out", str(Path(tmp) / out), "--quiet"]
        # as an installed wipcas runs: Python's bytecode cache on (pip byte-compiles an
        # install; this machine's environment sets PYTHONDONTWRITEBYTECODE), kept under tmp
        # so nothing is written into the source tree
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        # warm the compile cache for this structure and the bytecode cache (not timed)
        subprocess.run(cmd(4, "warm"), cwd=ROOT, capture_output=True, text=True, timeout=1800,
                       env=env)
        c = cmd(1000, "mc")
        t0 = time.perf_counter()
        p = subprocess.run(c, cwd=ROOT, capture_output=True, text=True, timeout=1800, env=env)
        wall = time.perf_counter() - t0
        summ = Path(tmp) / "mc" / "summary.json"
        summary = json.loads(summ.read_text()) if summ.is_file() else None
    src = "scenarios/robust.toml" + ("" if integrator == shipped else f" switched to {integrator}")
    out = {"label": f"wipcas mc --config {src} --n 1000 --seed 0 --quiet, whole process (start-up "
                    "+ 1000 runs + metrics + outputs; compile cache and bytecode cache warm)",
           "cmd": " ".join(["wipcas", *c[3:]]), "integrator": integrator,
           "shipped": integrator == shipped,
           "exit_status": p.returncode, "wall_s": wall if p.returncode == 0 else None,
           "theta_err_note": "not measured in the process (noise on; same integrator and "
                             "tolerances as the single-run row)"}
    if summary:
        out["summary"] = {k: summary.get(k) for k in ("n", "n_settled", "n_fell", "n_diverged",
                                                     "success_rate", "success_ci95", "runs_per_s",
                                                     "backend")}
    if p.returncode != 0:
        out["status"] = "failed"
        out["stderr"] = p.stderr[-800:]
    return out


EMBEDDED_LABEL = "embedded firmware API closed loop (double), 1 kHz, timed in C"


def embedded_inputs(edir):
    """The firmware of the paper scenario, written into edir/fw (``wipcas codegen``) and
    edir/gen (gen_ref.py: wip_scenario.h) by the ``gen`` target of embedded/Makefile, so the
    scenario, --tau-max and the commands are the Makefile's (nothing retyped here)."""
    cmd = ["make", "--no-print-directory", "-C", str(ROOT / "embedded"), "gen",
           f"BUILD={edir}", f"PY={sys.executable}"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{(p.stdout + p.stderr)[-1500:]}")
    return edir / "fw", edir / "gen"


def embedded_loop(args, edir):
    """benchmarks/c/fw_loop.c (the loop of embedded/host/wip_sim.c, no I/O) on the firmware of
    the paper scenario; compiled like the other C items (gcc -O2), double (WIP_SINGLE=0)."""
    for tool in ("make", "gcc"):
        if shutil.which(tool) is None:
            return {"label": EMBEDDED_LABEL, "status": f"not available: {tool} not found"}
    try:
        fw, gen = embedded_inputs(edir)
        host = ROOT / "embedded" / "host"
        srcs = [C_DIR / "fw_loop.c", fw / "wip_firmware.c", host / "plant_double.c",
                ROOT / "embedded" / "qemu" / "qemu_reference.c", gen / "wip_scenario_config.c",
                *(fw / f"{n}.c" for n in ("wip_controller_step", "wip_reference", "wip_plant_step"))]
        exe = C.gcc(srcs, edir / "fw_loop", defines=["WIP_SINGLE=0"],
                    includes=[fw, host, ROOT / "embedded" / "qemu", gen])
    except Exception as err:
        return {"label": EMBEDDED_LABEL, "status": "not available (build failed)",
                "error": str(err)[-800:]}
    cmd = [str(exe), str(max(1, args.repeats) + 1)] + (["0.5"] if args.quick else [])
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    ms = [float(v) for v in re.findall(r"loop_ms ([0-9.]+)", p.stdout)][1:]  # first = warm-up
    fin = re.search(r"final theta (\S+) status (\S+) steps (\d+) dt (\S+) saturated (\d+)", p.stdout)
    out = {"label": EMBEDDED_LABEL, "exit_status": p.returncode,
           "final_theta": float(fin.group(1)) if fin else None,
           "status_name": fin.group(2) if fin else None,
           "steps": int(fin.group(3)) if fin else None,
           "dt": float(fin.group(4)) if fin else None,
           "n_saturated": int(fin.group(5)) if fin else None,
           "inputs": f"make -C embedded gen BUILD={edir.relative_to(ROOT)} (embedded/Makefile: wipcas "
                     "codegen for its SCENARIO and TAU_MAX, gen_ref.py -> wip_scenario.h)",
           "note": "benchmarks/c/fw_loop.c: loop of embedded/host/wip_sim.c without CSV I/O, "
                   "wip_init included in each timed repeat"}
    if p.returncode == 0 and ms and out["status_name"] == "WIP_OK":
        out["time"] = stats(ms, "ms")
    else:
        out["status"] = ("not available (run failed: " + (p.stdout + p.stderr)[-300:] + ")")
    return out


def section_c(sc, cl, X0, args, res, build):
    out = {}
    gen = ROOT / "generated" / "c"
    ctrl_c = gen / "wip_controller_step.c"
    # --- embedded closed loop ------------------------------------------------------
    # benchmarks/c/fw_loop.c = the loop of embedded/host/wip_sim.c without I/O, timed in C
    out["embedded_loop"] = embedded_loop(args, build / "embedded")
    n_calls = 20000 if args.quick else 2000000

    def micro(fn_name, sources, inputs, includes):
        exe = C.gcc([C_DIR / "micro.c", *sources], build / f"micro_{fn_name}",
                    defines=[f"FN={fn_name}"], includes=includes)
        f_in = build / f"micro_{fn_name}_in.txt"
        f_in.write_text(" ".join(repr(float(v)) for v in inputs) + "\n")
        p = subprocess.run([str(exe), str(f_in), str(n_calls), str(max(1, args.repeats))],
                           capture_output=True, text=True, timeout=300)
        if p.returncode != 0:
            raise RuntimeError(p.stderr)
        ns = [float(x) for x in re.findall(r"ns_per_call ([0-9.]+)", p.stdout)]
        return stats(ns, "ns")

    # --- wip_plant -------------------------------------------------------------------
    pv = sc.vehicle.as_vector()
    x0 = X0[:7].copy()
    x0[4], x0[5], x0[6] = 0.3, 0.2, -0.1   # a generic (non-zero) operating point
    try:
        out["wip_plant"] = {"label": "generated/c/wip_plant.c, ns per call", "time":
                            micro("wip_plant", [gen / "wip_plant.c"], [*x0, 0.4, 0.6, *pv], [gen])}
    except Exception as err:
        out["wip_plant"] = {"label": "generated/c/wip_plant.c", "status": "not available",
                            "error": str(err)[:500]}
    # --- controller step (generated/c/wip_controller_step.c, optional) --------------
    # its interface (header): wip_controller_step(y[7], ref[7], a[100], dt, c[n_c]) -> (tau[2], a_next[100])
    ref0 = np.array(sc.trajectory.function()(0.5)).ravel()
    if ctrl_c.is_file():
        try:
            out["controller_step"] = {
                "label": "generated/c/wip_controller_step.c, ns per call",
                "time": micro("wip_controller_step", [ctrl_c],
                              [*X0[:7], *ref0, *X0[7:], 1e-3, *sc.controller.param_vector()], [gen]),
                "inputs": "y = initial state, ref = reference at t = 0.5 s, a = Theta-hat(0), dt = 1 ms, c = the controller's param_vector()"}
        except Exception as err:
            out["controller_step"] = {"label": "generated/c/wip_controller_step.c",
                                      "status": "not available", "error": str(err)[:500]}
    else:
        out["controller_step"] = {"label": "generated/c/wip_controller_step.c",
                                  "status": "not available (not generated yet; wip_plant timed only)"}

    # --- harness proxies: CasADi codegen of the same closed loop ----------------------
    if args.quick:
        out["proxy_controller_step"] = {"skipped": "--quick"}
        out["proxy_loop"] = {"skipped": "--quick"}
        return out
    gdir = build / "gen"
    h = 1e-3
    ctrl = sc.controller
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 7)
    a = ca.SX.sym("a", ctrl.n_adaptive)
    tau, a_dot, _ = ctrl.law(t, x, a, sc.trajectory.function()(t))
    fstep = ca.Function("bench_ctrl_step", [t, x, a], [tau, a + h * a_dot])
    try:
        src = C.codegen(fstep, gdir)
        out["proxy_controller_step"] = {
            "label": "PROXY (harness codegen, not embedded/): Controller.law + Euler update of "
                     "Theta-hat, ns per call",
            "time": micro("bench_ctrl_step", [src], [0.5, *X0[:7], *X0[7:]], [gdir])}
        if out["controller_step"].get("time"):
            out["proxy_controller_step"]["note"] = "generated/c/wip_controller_step.c exists: proxy is informational"
    except Exception as err:
        out["proxy_controller_step"] = {"status": "failed", "error": str(err)[:500]}
    try:
        tt, XX, ode = C.closed_loop_ode(sc, ca.DM(pv))
        step = C.rk4_step_function("bench_cl_rk4_step", tt, XX, ode, h)
        src = C.codegen(step, gdir)
        exe = C.gcc([C_DIR / "loop.c", src], build / "loop_cl", defines=["STEP=bench_cl_rk4_step"],
                    includes=[gdir])
        z0 = build / "loop_z0.txt"
        z0.write_text(" ".join(repr(float(v)) for v in [0.0, *X0]) + "\n")
        n_steps = int(round(sc.sim.t_end / h))
        p = subprocess.run([str(exe), str(z0), str(n_steps), str(max(1, args.repeats))],
                           capture_output=True, text=True, timeout=600)
        ms = [float(v) for v in re.findall(r"loop_ms ([0-9.]+)", p.stdout)]
        zf = np.array([float(v) for v in re.search(r"final (.*)", p.stdout).group(1).split()])
        # check against the same RK4 run through CasADi's VM (fold)
        zref = np.array(step.fold(n_steps)(np.concatenate([[0.0], X0])))[:, 0]
        out["proxy_loop"] = {
            "label": "PROXY (harness codegen, not embedded/): closed loop RK4 1 kHz, 20 s, timed in C",
            "time": stats(ms, "ms"), "n_steps": n_steps,
            "max_abs_diff_vs_casadi_vm": float(np.max(np.abs(zf - zref)))}
    except Exception as err:
        out["proxy_loop"] = {"status": "failed", "error": str(err)[:500]}
    return out


# ----------------------------------------------------------------------------- 7 sil
SIL_TAU_MAX = 50.0   # N*m: the firmware needs a finite torque limit; the paper run stays below it

SIL_COLD_CODE = """
import sys, time, json, dataclasses
t0 = time.perf_counter()
import wipcas.cgen.sil  # registers the firmware writer
from wipcas.sim import sampled
from wipcas.sim.scenario import Scenario, SimOptions
sc = Scenario.paper("corrected")
sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=float(sys.argv[1])),
                         controller=dataclasses.replace(sc.controller, torque_limit=float(sys.argv[2])),
                         implementation="firmware", precision="single")
t1 = time.perf_counter()
kit = sampled.kit_for(sc)
t2 = time.perf_counter()
impl = sampled.FirmwareImplementation(sc, kit)      # compiles the kit (empty cache) and loads it
t3 = time.perf_counter()
m = sampled.simulate_sampled(sc, impl).metrics
t4 = time.perf_counter()
print(json.dumps({"total_s": t4 - t0, "import_s": t1 - t0, "kit_s": t2 - t1,
                  "compile_and_load_s": t3 - t2, "first_run_s": t4 - t3, "outcome": m["outcome"]}))
"""


def section_sil(sc, args, res):
    """The firmware in the loop against the model in this run (docs/firmware-in-the-loop.md)."""
    from benchmarks.sil import fw
    from wipcas.sim import discrete, sampled
    th_ref = res["_th_ref"]
    base_s = res["items"]["baseline"]["time"]["median"]
    model = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller,
                                                                   torque_limit=SIL_TAU_MAX))
    f32, f64 = fw(sc, SIL_TAU_MAX, "single"), fw(sc, SIL_TAU_MAX, "double")
    n_samples = int(round(sc.sim.t_end / sampled.FIRMWARE_DT))
    what = (f"one {sc.sim.t_end:g} s paper run (tau_max {SIL_TAU_MAX:g} N m), warm: the "
            "library compiled and loaded, graphs built (compile excluded)")
    out = {"what": what, "tau_max": SIL_TAU_MAX, "samples": n_samples, "items": {}}
    its = out["items"]
    log("[7] firmware in the loop: warm-up (writes and compiles the kits unless cached) ...")
    t0 = time.perf_counter()
    simulate(f32), simulate(f64), simulate(model)
    out["warmup_s"] = time.perf_counter() - t0

    def row(key, label, fn, n=args.repeats):
        st, r = timed(fn, n)
        its[key] = {"label": label, "time": st}
        return r

    r_model = row("model", f"model: simulate(), the continuous loop ({sc.sim.integrator.value} "
                  f"{sc.sim.rk_step * 1e3:g} ms compiled), outputs + 33 diagnostic columns + "
                  "metrics: the baseline of this section", lambda: simulate(model))
    r32 = row("firmware_single", "firmware float32: simulate(), sampled loop in C (wip_sil_run), "
              "outputs + diagnostic columns + metrics", lambda: simulate(f32))
    r64 = row("firmware_double", "firmware double: simulate(), as above", lambda: simulate(f64))
    row("firmware_single_study_row", "firmware float32 as a study runs it: "
        "simulate_sampled(diagnostics=False) + metrics",
        lambda: sampled.simulate_sampled(f32, diagnostics=False).metrics)
    impl, loop = sampled.FirmwareImplementation(f32), sampled._loop(f32)

    def c_only():
        impl.reset()
        return impl.run(loop)
    row("wip_sil_run_only_single", f"firmware float32: wip_sil_run alone ({n_samples:,} samples, "
        "no outputs, no metrics)", c_only)
    for key in ("model", "firmware_single", "firmware_double"):
        r = {"model": r_model, "firmware_single": r32, "firmware_double": r64}[key]
        m = r.metrics
        its[key].update(theta_err=theta_err(r.columns["theta"], th_ref), outcome=m["outcome"],
                        n_saturated=m.get("n_saturated"), n_status=m.get("n_status"))
    model_s = its["model"]["time"]["median"]
    for v in its.values():
        v["x_model"] = v["time"]["median"] / model_s
        v["speedup_vs_baseline"] = base_s / v["time"]["median"]
    # accuracy, from the runs timed above
    n = min(len(r32.t), len(r64.t))
    out["float_vs_double"] = {
        "max_abs_dtheta_rad": float(np.abs(r32.columns["theta"][:n] - r64.columns["theta"][:n]).max()),
        "max_abs_dtau_Nm": float(max(np.abs(r32.columns[k][:n] - r64.columns[k][:n]).max()
                                     for k in ("tau_l", "tau_r")))}
    log("[7b] double firmware vs simulate_discrete (the Python sampled loop on CasADi's VM) ...")
    t0 = time.perf_counter()
    d = discrete.simulate_discrete(f64, t_end=sc.sim.t_end, tau_max=SIL_TAU_MAX)
    m = int(round(sc.sim.dt_out / discrete.DT))
    tau = np.column_stack([r64.columns["tau_l"], r64.columns["tau_r"]])[:-1]
    same_shape = r64.states.shape == d.x[::m].shape
    out["double_vs_simulate_discrete"] = {
        "max_abs_dx": float(np.abs(r64.states - d.x[::m]).max()) if same_shape else None,
        "max_abs_dtau": float(np.abs(tau - d.tau[::m]).max()) if same_shape else None,
        "bit_for_bit": bool(same_shape and np.array_equal(r64.states, d.x[::m])
                            and np.array_equal(tau, d.tau[::m])),
        "simulate_discrete_s": time.perf_counter() - t0}
    if args.quick:
        out["cold"] = {"skipped": "--quick"}
    else:
        log("[7c] firmware float32, cold: new process, empty cache (compile included) ...")
        cache = Path(__file__).resolve().parent / "build" / "sil_cold_cache"
        shutil.rmtree(cache, ignore_errors=True)
        env = dict(os.environ, WIPCAS_CACHE_DIR=str(cache))
        try:
            p = subprocess.run([sys.executable, "-c", SIL_COLD_CODE, f"{sc.sim.t_end:g}",
                                f"{SIL_TAU_MAX:g}"], cwd=ROOT, env=env, capture_output=True,
                               text=True, timeout=900)
            out["cold"] = (json.loads(p.stdout.strip().splitlines()[-1]) if p.returncode == 0
                           else {"status": "failed", "error": p.stderr[-800:]})
        finally:
            shutil.rmtree(cache, ignore_errors=True)
        out["cold"]["label"] = ("firmware float32, cold: new process, empty cache: import + "
                                "write the kit (wipcas codegen's C) + gcc -O2 + load + first run "
                                "(building the diagnostic maps included) + metrics (compile included)")
    return out


# ----------------------------------------------------------------------------- report
def ratio(base, item):
    try:
        return base["time"]["median"] / item["time"]["median"]
    except (KeyError, TypeError, ZeroDivisionError):
        return None


def summarise(res):
    it = res["items"]
    base = it["baseline"]
    base_s = base["time"]["median"]
    for v in it.values():
        if v.get("time"):
            v["speedup_vs_baseline"] = ratio(base, v)
    batches = [res[k] for k in ("batch", "batch_dopri5", "batch_numba_peer") if res.get(k, {}).get("runs_per_s")]
    if res.get("batch_dopri5", {}).get("metrics_only"):
        batches.append(res["batch_dopri5"]["metrics_only"])
    for v in batches:                  # runs/s x the baseline's seconds per run
        v["x_baseline"] = v["runs_per_s"]["median"] * base_s
    c = res["c"]
    el = c["embedded_loop"]
    emb = el.get("time")
    if emb and abs(el["steps"] * el["dt"] - 20.0) > 1e-9:
        emb = None  # the target is for the 20 s loop
    ctrl = c["controller_step"].get("time")
    cold = res.get("cold_dopri5", {}).get("cold", {})
    # the target's row: robust.toml with the integrator it names (the other rows switch it)
    mc = next((res[k] for k in MC_ROWS if res.get(k, {}).get("shipped")), res.get("mc_dopri5", {}))
    mc_reason = mc.get("reason") or mc.get("skipped") or (mc.get("stderr") and "wipcas mc failed")
    rk, dp = it["wipcas_rk"], it["wipcas_dopri5"]
    peer = it.get("numba_peer", {})
    pb = res.get("batch_numba_peer", {})
    fair = dp["theta_err"] <= base["theta_err"]
    bd = res["batch_dopri5"]["runs_per_s"]["median"]
    pf = res.get("printed_fall", {})
    sil = res.get("sil", {})
    sil_it = sil.get("items", {})
    il = peer.get("interleaved", {})
    il_med = lambda k: il[k]["median"] if k in il else None             # noqa: E731
    res["summary"] = {
        "ratios_from": ("interleaved rounds (items.numba_peer.interleaved)" if il else
                        "the items' medians, timed apart"),
        "single_run_speedup": (il_med("baseline_over_wipcas") or dp["speedup_vs_baseline"])
        if fair else None,
        "single_run_speedup_items": dp["speedup_vs_baseline"] if fair else None,
        "single_run_speedup_first_call": il_med("baseline_over_wipcas_first_call") if fair else None,
        "single_run_ms": dp["time"]["median"] * 1e3,
        "single_run_what": "dopri5 compiled, warm, 7 states + 33 diagnostics + compute_metrics",
        "rk_single_run_speedup": rk["speedup_vs_baseline"],
        "rk_single_run_ms": rk["time"]["median"] * 1e3,
        "rk43_single_run_ms": (it["wipcas_rk43"]["time"]["median"] * 1e3
                               if it.get("wipcas_rk43", {}).get("time") else None),
        "rk43_theta_err": it.get("wipcas_rk43", {}).get("theta_err"),
        "baseline_ms": base_s * 1e3,
        "numba_peer_single_ms": peer["time"]["median"] * 1e3 if peer.get("time") else None,
        "single_vs_numba_peer": (il_med("peer_over_wipcas")
                                 or ((peer["time"]["median"] / dp["time"]["median"])
                                     if peer.get("time") else None)),
        "single_vs_numba_peer_first_call": il_med("peer_over_wipcas_first_call"),
        "cold_start_s": cold.get("total_s"),
        "cold_compile_s": cold.get("compile_or_load_s"),
        "rk_cold_start_s": res.get("cold", {}).get("cold", {}).get("total_s"),
        "batch_runs_per_s": bd,
        "batch_x_baseline": res["batch_dopri5"]["x_baseline"],
        "batch_metrics_only_runs_per_s": (res["batch_dopri5"].get("metrics_only") or {}).get(
            "runs_per_s", {}).get("median"),
        "rk_batch_runs_per_s": res["batch"]["runs_per_s"]["median"],
        "numba_peer_batch_runs_per_s": pb["runs_per_s"]["median"] if pb.get("runs_per_s") else None,
        "batch_vs_numba_peer": (il_med("batch_peer_over_wipcas")
                                or (bd / pb["runs_per_s"]["median"] if pb.get("runs_per_s")
                                    else None)),
        "mc_1000_wall_s": mc.get("wall_s"),
        "mc_1000_integrator": mc.get("integrator"),
        # the same wall time at the baseline's speed when issue 18 set the 2 s (BASELINE_REF_S):
        # this machine's speed moves by up to 2x between phases (a reading, not a target)
        "mc_1000_wall_s_at_ref_baseline": (mc["wall_s"] * BASELINE_REF_S / base_s
                                           if mc.get("wall_s") else None),
        "rk_mc_1000_wall_s": res.get("mc", {}).get("wall_s"),
        "dopri5_mc_1000_wall_s": res.get("mc_dopri5", {}).get("wall_s"),
        "rk43_mc_1000_wall_s": res.get("mc_rk43", {}).get("wall_s"),
        "printed_fall_time_err_ms": pf.get("err_ms"),
        "baseline_theta_err": base["theta_err"],
        "wipcas_theta_err": dp["theta_err"],
        "rk_theta_err": rk["theta_err"],
        "numba_peer_theta_err": peer.get("theta_err"),
        "firmware_run_x_model": sil_it.get("firmware_single_study_row", {}).get("x_model"),
        "firmware_run_ms": (sil_it["firmware_single_study_row"]["time"]["median"] * 1e3
                            if "firmware_single_study_row" in sil_it else None),
        "firmware_full_x_model": sil_it.get("firmware_single", {}).get("x_model"),
        "firmware_float_vs_double_max_dtheta": sil.get("float_vs_double", {}).get("max_abs_dtheta_rad"),
        "firmware_double_vs_discrete_max_dx": sil.get("double_vs_simulate_discrete", {}).get("max_abs_dx"),
        "c_loop_ms": emb["median"] if emb else None,
        "c_loop_x_baseline": base_s / (emb["median"] * 1e-3) if emb else None,
        "controller_step_ns": ctrl["median"] if ctrl else None,
        "controller_step_x_baseline": ((base_s / base["nfev"]) / (ctrl["median"] * 1e-9)
                                       if ctrl and base.get("nfev") else None),
        "c_targets_note": ("c_loop_x_baseline: the baseline run's seconds / the 20 s firmware "
                           "loop's; controller_step_x_baseline: the baseline's seconds per "
                           "right-hand-side evaluation (NumPy controller + plant) / one "
                           "generated C controller step's; goals = issue 8's 20 ms and 500 ns "
                           f"at a {BASELINE_REF_S * 1e3:g} ms baseline"),
        "note": ("speed-ups count only when the wipcas error (max |theta - theta_ref|, reference "
                 "cvodes rtol 1e-10) is no larger than the baseline's; the headline figures are "
                 "dopri5's (rk: rk_*); shared 2-core machine"),
    }
    if mc.get("wall_s") is None:
        res["summary"]["mc_1000_wall_s_reason"] = mc_reason or "not measured"
    s = res["summary"]
    peer_reason = peer.get("status") or res.get("batch_numba_peer", {}).get("status") or "not measured"
    res["targets"] = {
        "single_run_speedup": target("single_run_speedup", s["single_run_speedup"],
                                     None if fair else "wipcas less accurate than the baseline"),
        "single_vs_numba_peer": target("single_vs_numba_peer", s["single_vs_numba_peer"], peer_reason),
        "cold_start_s": target("cold_start_s", s["cold_start_s"], "not measured (--quick)"),
        "batch_runs_per_s": target("batch_runs_per_s", s["batch_runs_per_s"]),
        "batch_vs_numba_peer": target("batch_vs_numba_peer", s["batch_vs_numba_peer"], peer_reason),
        "batch_metrics_only_runs_per_s": target("batch_metrics_only_runs_per_s",
                                                s["batch_metrics_only_runs_per_s"]),
        "mc_1000_wall_s": target("mc_1000_wall_s", s["mc_1000_wall_s"], s.get("mc_1000_wall_s_reason")),
        "printed_fall_time_err_ms": target("printed_fall_time_err_ms", s["printed_fall_time_err_ms"],
                                           pf.get("status") or pf.get("skipped") or "no fall time"),
        "c_loop_x_baseline": target("c_loop_x_baseline", s["c_loop_x_baseline"]),
        "controller_step_x_baseline": target("controller_step_x_baseline",
                                             s["controller_step_x_baseline"]),
    }


def fmt_t(st):
    if not st:
        return "not available"
    u = st["unit"]
    if u == "s":
        return f"{st['min'] * 1e3:9.2f} {st['median'] * 1e3:9.2f} {st['max'] * 1e3:9.2f} ms"
    return f"{st['min']:9.2f} {st['median']:9.2f} {st['max']:9.2f} {u}"


def table_rows(res):
    """(item, median, x baseline, theta error, note) rows: the stdout table and the README."""
    rows = []
    it = res["items"]
    for k in ("baseline", "wipcas_rk", "wipcas_dopri5", "wipcas_rk43", "numba_peer",
              "wipcas_cvodes", "wipcas_rk_vm", "wipcas_dopri5_vm"):
        v = it.get(k)
        if not v or not v.get("time"):
            continue
        r = v.get("speedup_vs_baseline")
        note = ""
        if k == "wipcas_dopri5":
            note = (f"simulate() alone {v['simulate_only']['median'] * 1e3:.2f} ms, "
                    f"compute_metrics alone {v['compute_metrics_only']['median'] * 1e3:.2f} ms")
        elif k == "numba_peer":
            note = (f"|θ − θ_wipcas dopri5| {v['max_abs_dtheta_vs_wipcas_dopri5']:.1e}; "
                    f"{v['n_steps']} steps, {v['n_rhs']} rhs; first call (numba compile or cache "
                    f"load) {v['first_call_s']:.1f} s")
        elif k == "wipcas_dopri5_vm":
            note = f"max |X − X_compiled| {v['max_abs_state_diff_vs_compiled']:.1e} (tol {v['tol']:g})"
        elif k == "wipcas_rk43":
            note = v["note"]
        elif k == "wipcas_rk_vm":
            note = f"max |θ − θ_compiled| {v['max_abs_diff_vs_compiled']:.1e}"
        rows.append((v["label"], f"{v['time']['median'] * 1e3:.2f} ms", f"{r:.1f}" if r else "",
                     f"{v['theta_err']:.1e}", note))
    for ck in ("cold", "cold_dopri5"):
        cold = res.get(ck, {})
        for key in ("cold", "cached"):
            v = cold.get(key)
            if isinstance(v, dict) and "total_s" in v:
                te = v.get("theta_err")
                rows.append((cold[f"label_{key}"], f"{v['total_s']:.2f} s", "",
                             f"{te:.1e}" if te is not None else "",
                             f"compile/load {v['compile_or_load_s']:.2f} s, graph {v['build_graph_s']:.2f} s, "
                             f"import {v['import_s']:.2f} s, first run {v['first_run_s']:.2f} s"))
    for bk in ("batch", "batch_dopri5", "batch_numba_peer"):
        b = res.get(bk)
        if not b or not b.get("runs_per_s"):
            continue
        eq = b["batch_equals_single"]
        eq = eq["bit_identical"] if isinstance(eq, dict) else eq
        note = f"batch == single bit for bit: {eq}"
        if bk == "batch_numba_peer":
            note += f"; max |θ − θ_wipcas batch| {b['max_abs_dtheta_vs_wipcas_batch']:.1e}"
        te = b.get("theta_err")
        rows.append((b["label"], f"{b['runs_per_s']['median']:.0f} runs/s",
                     f"{b['x_baseline']:.1f}" if b.get("x_baseline") else "",
                     f"{te:.1e}" if te is not None else "", note + (
                         f" (θ err of run {b['theta_err_run']})" if te is not None else "")))
        lo = b.get("metrics_only")
        if lo and lo.get("runs_per_s"):
            rows.append((lo["label"], f"{lo['runs_per_s']['median']:.0f} runs/s",
                         f"{lo['x_baseline']:.1f}" if lo.get("x_baseline") else "", "",
                         f"metrics == the full batch's (all {lo['metrics_equal_full_batch']['runs']} "
                         f"runs): {lo['metrics_equal_full_batch']['equal']}"))
    for mk in MC_ROWS:
        mc = res.get(mk, {})
        if mc.get("wall_s") is not None:
            sm = mc.get("summary") or {}
            rows.append((mc["label"], f"{mc['wall_s']:.2f} s", "", "",
                         f"success rate {sm.get('success_rate')}, CI95 {sm.get('success_ci95')}"))
        else:
            rows.append((f"wipcas mc --n 1000 ({mc.get('integrator', MC_ROWS[mk])})",
                         "not measured", "", "",
                         mc.get("reason") or mc.get("skipped") or mc.get("stderr", "")[-200:]))
    pf = res.get("printed_fall", {})
    if pf.get("err_ms") is not None:
        rows.append((pf["label"], f"{pf['err_ms']:.3f} ms", "", "",
                     f"t_fall dopri5 {pf['t_fall_dopri5']:.5f} s, cvodes 1e-10 {pf['t_fall_ref']:.5f} s"))
    sil = res.get("sil", {})
    fd, dd = sil.get("float_vs_double", {}), sil.get("double_vs_simulate_discrete", {})
    for k, v in sil.get("items", {}).items():
        note = f"× model {v['x_model']:.2f}"
        if k == "firmware_single" and fd:
            note += f"; max |θ_f32 − θ_f64| {fd['max_abs_dtheta_rad']:.1e} rad"
        elif k == "firmware_double" and dd:
            note += (f"; max |x − x_simulate_discrete| {dd['max_abs_dx']:.1e}"
                     + (" (bit for bit)" if dd.get("bit_for_bit") else ""))
        te = v.get("theta_err")
        r = v.get("speedup_vs_baseline")
        rows.append((v["label"], f"{v['time']['median'] * 1e3:.2f} ms", f"{r:.1f}" if r else "",
                     f"{te:.1e}" if te is not None else "", note))
    cold = sil.get("cold", {})
    if "total_s" in cold:
        rows.append((cold["label"], f"{cold['total_s']:.2f} s", "", "",
                     f"compile + load {cold['compile_and_load_s']:.2f} s, kit {cold['kit_s']:.2f} s, "
                     f"import {cold['import_s']:.2f} s, first run {cold['first_run_s']:.2f} s"))
    for k, v in res["c"].items():
        if v.get("time"):
            st = v["time"]
            note = (f"{v['steps']} steps, {v['status_name']}, final θ {v['final_theta']:.3g} rad"
                    if k == "embedded_loop" else "")
            rows.append((v.get("label", k), f"{st['median']:.3g} {st['unit']}", "", "", note))
    return rows


def print_table(res):
    m = res["machine"]
    lines = ["", f"wipcas benchmarks  ({m['cpu_model']}, {m['cores']} cores, load "
             f"{m['load_avg_at_start']}, {m['date']}; shared machine)",
             f"{'item':70s} {'median':>16s} {'x base':>7s} {'theta err':>9s}"]
    for lab, med, r, err, note in table_rows(res):
        lines.append(f"{lab[:70]:70s} {med:>16s} {r:>7s} {err:>9s}  {note}")
    a = res["agreement"]
    lines.append(f"agreement: max |dtheta| baseline vs wipcas = {a['max_abs_dtheta_baseline_vs_wipcas']:.3g} rad "
                 f"(tol {a['tol']:g}) -> {'PASSED' if a['passed'] else 'FAILED'}")
    if interleaved_text(res):
        lines.append(interleaved_text(res))
    lines.append("targets:")
    for k, v in res["targets"].items():
        val = v["value"]
        ratio_s = f"  ratio {v['ratio']:.2f}" if "ratio" in v else ""
        lines.append(f"  {k:20s} goal {v['goal']:10s} value {('%.4g' % val) if val is not None else '-':>9s}"
                     f"{ratio_s}  -> {v['status']}")
    print("\n".join(lines), flush=True)


def interleaved_text(res) -> str | None:
    """One line on the interleaved ratios the targets use, or None without them."""
    il = res["items"].get("numba_peer", {}).get("interleaved")
    if not il:
        return None
    f = lambda k: "%.3g (%.3g-%.3g)" % (il[k]["median"], il[k]["min"], il[k]["max"])   # noqa: E731
    text = (f"interleaved ({il['single_rounds']} single / {il['batch_rounds']} batch rounds, "
            f"median (min-max) of per-round ratios; the targets' source): baseline / wipcas "
            f"{f('baseline_over_wipcas')}, numba peer / wipcas {f('peer_over_wipcas')}, "
            f"batch numba peer / wipcas {f('batch_peer_over_wipcas')}")
    if "peer_over_wipcas_first_call" in il:
        text += (f"; the single runs warm (median of {il['warm_calls_per_turn']} calls per "
                 f"turn); each turn's first call, right after another contender: baseline / "
                 f"wipcas {f('baseline_over_wipcas_first_call')}, numba peer / wipcas "
                 f"{f('peer_over_wipcas_first_call')}")
    return text


README_BEGIN = "<!-- bench-table:begin (written by benchmarks/run.py) -->"
README_END = "<!-- bench-table:end -->"


def readme_table(res):
    m = res["machine"]
    out = [README_BEGIN, "",
           f"Measured {m['date']} on a shared 2-core machine ({m['cpu_model']}, load "
           f"{m['load_avg_at_start']} at start; other jobs may have run): numbers are noisy.",
           "θ err = max |θ − θ_ref| over the run, θ_ref from cvodes at rtol 1e-10, atol 1e-12.", "",
           "| item | median | × baseline | θ err | note |", "|---|---|---|---|---|"]
    for lab, med, r, err, note in table_rows(res):
        out.append(f"| {lab} | {med} | {r} | {err} | {note} |")
    if interleaved_text(res):
        out += ["", interleaved_text(res) + "."]
    out += ["", "| target | goal | value | ratio | status |", "|---|---|---|---|---|"]
    for k, v in res["targets"].items():
        val = v["value"]
        out.append(f"| {k} | {v['goal']} | {('%.4g' % val) if val is not None else '-'} | "
                   f"{('%.2f' % v['ratio']) if 'ratio' in v else '-'} | {v['status']} |")
    out += ["", README_END]
    return "\n".join(out)


def write_atomic(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes (t_end 0.5 s, N 4, 1 repeat, no cold/mc runs)")
    ap.add_argument("--out", default="benchmarks/results.json")
    ap.add_argument("--no-peer", action="store_true",
                    help="skip the numba peer (benchmarks/peers/numba_dp5.py)")
    ap.add_argument("--peer", action="store_true", help="run the numba peer with --quick too")
    ap.add_argument("--no-sil", action="store_true",
                    help="skip section 7, the firmware in the loop (needs a C compiler)")
    ap.add_argument("--readme", default=None,
                    help="README to update between the bench-table markers (default: "
                         "benchmarks/README.md unless --quick)")
    args = ap.parse_args(argv)
    global QUICK
    QUICK = args.quick
    if args.quick:
        args.repeats = 1
        args.batch = min(args.batch, 4)
    if args.repeats < 1 or args.batch < 1:
        ap.error("--repeats and --batch must be >= 1")
    # rk explicitly: the rows named rk stay rk whatever [sim] integrator defaults to
    sc = Scenario.paper("corrected", sim=SimOptions(integrator="rk"))
    if args.quick:
        sc = dataclasses.replace(sc, sim=SimOptions(t_end=0.5, integrator="rk"))
    res = {"machine": machine_info(), "config": {"repeats": args.repeats, "batch": args.batch,
                                                 "quick": args.quick, "t_end": sc.sim.t_end,
                                                 "dt_out": sc.sim.dt_out, "rk_step": sc.sim.rk_step,
                                                 "scenario": sc.name},
           "items": {}}
    build = Path(__file__).resolve().parent / "build" / ("quick" if args.quick else "full")
    X0 = section_wipcas(sc, args, res)
    log("[4] C ...")
    res["c"] = section_c(sc, None, X0, args, res, build)
    log("[5] batch (rk) ...")
    res["batch"] = section_batch(sc, args, res, "rk")
    log("[5b] batch (dopri5) ...")
    res["batch_dopri5"] = section_batch(sc, args, res, "dopri5")
    if args.no_peer or (args.quick and not args.peer):
        res["items"]["numba_peer"] = {"status": "skipped (" + ("--no-peer" if args.no_peer else
                                      "--quick without --peer: numba's first compile takes ~40 s") + ")"}
    else:
        peer = section_peer(sc, args, res)
        if "batch" in peer:
            res["batch_numba_peer"] = peer.pop("batch")
        res["items"]["numba_peer"] = peer
    log("[6] wipcas mc --n 1000 (rk, dopri5, rk43) ...")
    for key, integrator in MC_ROWS.items():
        res[key] = section_mc(args, integrator)
    if args.no_sil:
        res["sil"] = {"skipped": "--no-sil"}
    else:
        res["sil"] = section_sil(sc, args, res)
    for key in [k for k in res if k.startswith("_")]:
        del res[key]
    for key in ("batch", "batch_dopri5"):
        for k in [k for k in res[key] if k.startswith("_")]:
            del res[key][k]
    summarise(res)
    print_table(res)
    write_atomic(Path(args.out), json.dumps(res, indent=2, default=float))
    log(f"wrote {args.out}")
    readme = args.readme or (None if args.quick else str(Path(__file__).resolve().parent / "README.md"))
    if readme:
        p = Path(readme)
        text = p.read_text() if p.is_file() else ""
        table = readme_table(res)
        if README_BEGIN in text and README_END in text:
            text = text[:text.index(README_BEGIN)] + table + text[text.index(README_END) + len(README_END):]
        else:
            text = text.rstrip() + "\n\n" + table + "\n"
        write_atomic(p, text)
        log(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
