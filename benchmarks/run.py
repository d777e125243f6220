"""Benchmark harness: baseline (NumPy + SciPy) vs wipcas vs generated C.

    python -m benchmarks.run [--repeats 5] [--batch 1000] [--quick] [--out benchmarks/results.json]

Sections (see the table printed at the end, ``results.json`` and ``benchmarks/README.md``):
  1 reference     cvodes rtol 1e-10 atol 1e-12 (wipcas simulate); every path's accuracy is
                  max |theta - theta_ref| on the output grid
  2 baseline      hand-written NumPy closed loop + solve_ivp RK45 (benchmarks/baseline.py);
                  must reproduce wipcas (max |dtheta| <= 1e-5 rad, asserted)
  3 wipcas        simulate(): rk (default, compiled) warm; cold (new process, empty cache:
                  graph + C generation + compile + run) and cached (new process, library on
                  disk); cvodes (rtol 1e-6); the same rk loop on CasADi's VM
  4 C             the loop of embedded/host/wip_sim.c (benchmarks/c/fw_loop.c, no I/O) on the
                  firmware `make -C embedded gen` writes into benchmarks/build/; micro-benchmarks
  5 batch         N paper scenarios with +-20 % mismatch of the true vehicle, states and
                  metrics, simulate_batch(workers=2); each sampled batch run == its single run
  6 mc            `wipcas mc --n 1000` on scenarios/robust.toml as a whole process
Every warm item: warm-up, then >= --repeats runs; min / median / max; ratios are baseline
median / item median from this same run.  ``summary`` holds the headline figures.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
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
# issue 8 targets: (goal, stretch, "higher"/"lower" is better)
TARGETS = {
    "single_run_speedup": (40.0, 60.0, "higher"),      # x the baseline, warm, full output
    "cold_start_s": (15.0, None, "lower"),             # first run, compilation included
    "batch_runs_per_s": (1000.0, 2000.0, "higher"),    # 2 cores
    "mc_1000_wall_s": (5.0, None, "lower"),            # wipcas mc --n 1000, whole process
    "c_loop_ms": (20.0, None, "lower"),                # 20 s at 1 kHz, embedded C
    "controller_step_ns": (500.0, None, "lower"),
}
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


def log(msg):
    print(msg, flush=True)


def theta_err(theta, ref):
    return float(np.max(np.abs(np.asarray(theta) - ref)))


COLD_CODE = """
import sys, time, json
t0 = time.perf_counter()
from wipcas.sim.scenario import Scenario, SimOptions
from wipcas.sim.closedloop import simulate, closed_loop, structure_of
sc = Scenario.paper("corrected")
if len(sys.argv) > 1:
    sc = Scenario.paper("corrected", sim=SimOptions(t_end=float(sys.argv[1])))
t1 = time.perf_counter()
cl = closed_loop(structure_of(sc)); cl.step
t2 = time.perf_counter()
lib = cl.compiled
t3 = time.perf_counter()
r = simulate(sc)
t4 = time.perf_counter()
print(json.dumps({"total_s": t4 - t0, "import_s": t1 - t0, "build_graph_s": t2 - t1,
                  "compile_or_load_s": t3 - t2, "first_run_s": t4 - t3, "compiled": lib is not None,
                  "message": r.message, "theta_end": float(r.columns["theta"][-1])}))
"""


def cold_runs(args, cache_dir):
    """Cold (empty cache) and cached (library on disk) first runs in new processes."""
    out = {}
    env = dict(os.environ, WIPCAS_CACHE_DIR=str(cache_dir))
    shutil.rmtree(cache_dir, ignore_errors=True)
    extra = ["0.5"] if args.quick else []
    for label in ("cold", "cached"):
        p = subprocess.run([sys.executable, "-c", COLD_CODE, *extra], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=600)
        if p.returncode != 0:
            out[label] = {"status": "failed", "error": p.stderr[-800:]}
            continue
        out[label] = json.loads(p.stdout.strip().splitlines()[-1])
    out["label_cold"] = ("new process, empty cache: import + build the CasADi graph + generate C "
                         "+ cc -O3 + load + first simulate()")
    out["label_cached"] = ("new process, compiled library on disk: import + build the graph "
                           "+ load + first simulate()")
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
    st_base, (tb, Xb, binfo) = timed(
        lambda: B.simulate(loop, X0, opts.t_end, opts.dt_out, 1e-6, 1e-8), args.repeats)
    items["baseline"] = {
        "label": "baseline NumPy + scipy solve_ivp RK45 (rtol 1e-6, atol 1e-8), warm",
        "time": st_base, "nfev": binfo["nfev"], "theta_err": theta_err(Xb[:, 3], th_ref),
        "setup_s_sympy_derive_and_lambdify": setup_s,
        "note": "setup (SymPy derivation + lambdify) not timed; rhs evaluations per run = nfev"}

    # --- 3. wipcas paths -----------------------------------------------------------
    log("[3] wipcas simulate(), rk (default, compiled) ...")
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
        res["cold"] = cold_runs(args, Path(__file__).resolve().parent / "build" / "cold_cache")
    return X0


def section_batch(sc, args, res):
    from wipcas.sim.run import simulate_batch
    from wipcas.sim.metrics import compute_metrics
    N = args.batch
    rng = np.random.default_rng(20150101)
    names = [k for k in sc.vehicle.as_dict() if k != "g"]       # gravity is not uncertain
    scs = []
    for i in range(N):
        v = sc.vehicle.replace(**{k: sc.vehicle.as_dict()[k] * rng.uniform(0.8, 1.2) for k in names})
        scs.append(dataclasses.replace(sc, vehicle=v, name=f"batch_{i}"))
    simulate_batch(scs[:4], workers=2)                            # warm-up (thread map built)
    out = {"label": f"batch: {N} paper runs, true vehicle +-20 % uniform on the 9 physical "
                    "parameters (seed 20150101, controller keeps the nominal), rk compiled, "
                    "states + diagnostics + metrics, simulate_batch(workers=2)", "N": N}
    samples = []
    for _ in range(max(1, min(3, args.repeats))):
        t0 = time.perf_counter()
        rs = simulate_batch(scs, workers=2)
        ms = [compute_metrics(x) for x in rs]
        samples.append(N / (time.perf_counter() - t0))
    out["runs_per_s"] = stats(samples, "runs/s")
    out["outcomes"] = {k: sum(m["outcome"] == k for m in ms) for k in ("settled", "completed", "fell", "diverged")}
    # the broken benchmark's lesson: check batch runs against single runs
    idx = sorted(set(int(i) for i in rng.integers(0, N, 5)))
    same = all(np.array_equal(rs[i].columns[k], simulate(scs[i]).columns[k], equal_nan=True)
               for i in idx for k in ("theta", "tau_l", "x_e"))
    out["batch_equals_single"] = {"checked_runs": idx, "bit_identical": bool(same)}
    if not same:
        raise AssertionError("a batch run differs from its single run")
    out["distinct_theta_at_2s"] = len({float(x.columns["theta"][min(200, len(x.t) - 1)]) for x in rs[:8]})
    return out


def section_mc(args):
    if args.quick:
        return {"skipped": "--quick"}
    cfg = ROOT / "scenarios" / "robust.toml"
    try:
        import wipcas.cli.commands.mc  # noqa: F401  (is the subcommand there?)
    except ImportError as err:
        return {"status": "not available", "reason": f"wipcas mc is not in this checkout ({err})"}
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "wipcas", "mc", "--config", str(cfg), "--n", "1000",
               "--seed", "0", "--out", str(Path(tmp) / "mc"), "--quiet"]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t0
        summ = Path(tmp) / "mc" / "summary.json"
        summary = json.loads(summ.read_text()) if summ.is_file() else None
    out = {"label": "wipcas mc --config scenarios/robust.toml --n 1000 --seed 0 --quiet, whole "
                    "process (start-up, compile cache warm)", "cmd": " ".join(cmd[1:]),
           "exit_status": p.returncode, "wall_s": wall if p.returncode == 0 else None}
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


# ----------------------------------------------------------------------------- report
def ratio(base, item):
    try:
        return base["time"]["median"] / item["time"]["median"]
    except (KeyError, TypeError, ZeroDivisionError):
        return None


def summarise(res):
    it = res["items"]
    base = it["baseline"]
    for v in it.values():
        if v.get("time"):
            v["speedup_vs_baseline"] = ratio(base, v)
    c = res["c"]
    el = c["embedded_loop"]
    emb = el.get("time")
    if emb and abs(el["steps"] * el["dt"] - 20.0) > 1e-9:
        emb = None  # the target is for the 20 s loop
    ctrl = c["controller_step"].get("time")
    cold = res.get("cold", {}).get("cold", {})
    mc = res.get("mc", {})
    mc_reason = mc.get("reason") or mc.get("skipped") or (mc.get("stderr") and "wipcas mc failed")
    rk = it["wipcas_rk"]
    fair = rk["theta_err"] <= base["theta_err"]
    res["summary"] = {
        "single_run_speedup": rk["speedup_vs_baseline"] if fair else None,
        "single_run_ms": rk["time"]["median"] * 1e3,
        "baseline_ms": base["time"]["median"] * 1e3,
        "cold_start_s": cold.get("total_s"),
        "cold_compile_s": cold.get("compile_or_load_s"),
        "batch_runs_per_s": res["batch"]["runs_per_s"]["median"],
        "mc_1000_wall_s": mc.get("wall_s"),
        "baseline_theta_err": base["theta_err"],
        "wipcas_theta_err": rk["theta_err"],
        "note": ("speed-ups count only when the wipcas error (max |theta - theta_ref|, reference "
                 "cvodes rtol 1e-10) is no larger than the baseline's; shared 2-core machine"),
    }
    if mc.get("wall_s") is None:
        res["summary"]["mc_1000_wall_s_reason"] = mc_reason or "not measured"
    s = res["summary"]
    res["targets"] = {
        "single_run_speedup": target("single_run_speedup", s["single_run_speedup"],
                                     None if fair else "wipcas less accurate than the baseline"),
        "cold_start_s": target("cold_start_s", s["cold_start_s"], "not measured (--quick)"),
        "batch_runs_per_s": target("batch_runs_per_s", s["batch_runs_per_s"]),
        "mc_1000_wall_s": target("mc_1000_wall_s", s["mc_1000_wall_s"], s.get("mc_1000_wall_s_reason")),
        "c_loop_ms": target("c_loop_ms", emb["median"] if emb else None),
        "controller_step_ns": target("controller_step_ns", ctrl["median"] if ctrl else None),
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
    for k in ("baseline", "wipcas_rk", "wipcas_cvodes", "wipcas_rk_vm"):
        v = it.get(k)
        if not v or not v.get("time"):
            continue
        r = v.get("speedup_vs_baseline")
        rows.append((v["label"], f"{v['time']['median'] * 1e3:.2f} ms", f"{r:.1f}" if r else "",
                     f"{v['theta_err']:.1e}", ""))
    cold = res.get("cold", {})
    for key in ("cold", "cached"):
        v = cold.get(key)
        if isinstance(v, dict) and "total_s" in v:
            rows.append((cold[f"label_{key}"], f"{v['total_s']:.2f} s", "", "",
                         f"compile/load {v['compile_or_load_s']:.2f} s, graph {v['build_graph_s']:.2f} s, "
                         f"import {v['import_s']:.2f} s"))
    b = res["batch"]
    rows.append((b["label"], f"{b['runs_per_s']['median']:.0f} runs/s", "", "",
                 f"batch == single: {b['batch_equals_single']['bit_identical']}"))
    mc = res.get("mc", {})
    if mc.get("wall_s") is not None:
        sm = mc.get("summary") or {}
        rows.append((mc["label"], f"{mc['wall_s']:.2f} s", "", "",
                     f"success rate {sm.get('success_rate')}, CI95 {sm.get('success_ci95')}"))
    else:
        rows.append(("wipcas mc --n 1000", "not measured", "", "",
                     res["summary"].get("mc_1000_wall_s_reason", "")))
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
    lines.append("targets:")
    for k, v in res["targets"].items():
        val = v["value"]
        ratio_s = f"  ratio {v['ratio']:.2f}" if "ratio" in v else ""
        lines.append(f"  {k:20s} goal {v['goal']:10s} value {('%.4g' % val) if val is not None else '-':>9s}"
                     f"{ratio_s}  -> {v['status']}")
    print("\n".join(lines), flush=True)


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
    sc = Scenario.paper("corrected")
    if args.quick:
        sc = dataclasses.replace(sc, sim=SimOptions(t_end=0.5))
    res = {"machine": machine_info(), "config": {"repeats": args.repeats, "batch": args.batch,
                                                 "quick": args.quick, "t_end": sc.sim.t_end,
                                                 "dt_out": sc.sim.dt_out, "rk_step": sc.sim.rk_step,
                                                 "scenario": sc.name},
           "items": {}}
    build = Path(__file__).resolve().parent / "build" / ("quick" if args.quick else "full")
    X0 = section_wipcas(sc, args, res)
    log("[4] C ...")
    res["c"] = section_c(sc, None, X0, args, res, build)
    log("[5] batch ...")
    res["batch"] = section_batch(sc, args, res)
    log("[6] wipcas mc --n 1000 ...")
    res["mc"] = section_mc(args)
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
