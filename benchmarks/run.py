"""Benchmark harness: baseline (NumPy + SciPy) vs wipcas vs generated C.

    python -m benchmarks.run [--repeats 5] [--batch 200] [--quick] [--out benchmarks/results.json]

Sections (see the table printed at the end and ``results.json``):
  1 baseline      hand-written NumPy closed loop + solve_ivp RK45 (benchmarks/baseline.py);
                  must reproduce wipcas (max |dtheta| <= 1e-5 rad, asserted)
  2 wipcas        simulate(scenario) (cvodes); + jit-compiled rhs variant (kept if faster)
  3 wipcas rk     SimOptions(integrator='rk', rk_step=1e-3)
  4 C             embedded/host/wip_sim.c closed loop (if present), micro-benchmarks
  5 batch         N scenarios with +-20 % parameter mismatch, serial vs thread map
Every timed item: warm-up, then >= --repeats runs; min / median / max; ratios are
baseline median / item median from this same run.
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
from wipcas.closedloop import ClosedLoop, simulate
from wipcas.scenario import Scenario, SimOptions

AGREEMENT_TOL = 1e-5  # rad, max |theta_baseline - theta_wipcas|
TARGETS = {
    "wipcas_speedup": 35.0,      # x faster than baseline
    "c_loop_ms": 20.0,           # 20 s at 1 kHz
    "controller_step_ns": 500.0,
    "batch_runs_per_s": 100.0,
}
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


def target(value, goal, better="lower"):
    if QUICK:
        return "n/a (--quick sizes)"
    if value is None:
        return "not available"
    ok = value <= goal if better == "lower" else value >= goal
    return "met" if ok else "missed"


def log(msg):
    print(msg, flush=True)


# ----------------------------------------------------------------------------- sections
def section_baseline_and_wipcas(sc, args, res):
    opts = sc.sim
    cl = ClosedLoop(sc)
    X0 = cl.initial_state()

    # --- 1. baseline -------------------------------------------------------------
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
    # pointwise check of the right-hand side against ClosedLoop.rhs
    rng = np.random.default_rng(0)
    rhs_err = 0.0
    for _ in range(50):
        X = X0 + 0.1 * rng.standard_normal(X0.size)
        t = float(rng.uniform(0, opts.t_end))
        a, b = loop.rhs(t, X), np.array(cl.rhs(t, X)).ravel()
        rhs_err = max(rhs_err, float(np.max(np.abs(a - b) / (1 + np.abs(b)))))

    def run_baseline():
        return B.simulate(loop, X0, opts.t_end, opts.dt_out, opts.rtol, opts.atol)

    log("[1] baseline (NumPy + solve_ivp RK45) ...")
    st_base, (tb, Xb, binfo) = timed(run_baseline, args.repeats)
    res["items"]["baseline"] = {
        "label": "baseline NumPy + scipy solve_ivp RK45 (rtol 1e-6, atol 1e-8)",
        "time": st_base, "nfev": binfo["nfev"], "setup_s_sympy_derive_and_lambdify": setup_s,
        "note": "setup (SymPy derivation + lambdify) not timed; rhs evaluations per run = nfev"}

    # --- 2. wipcas API -----------------------------------------------------------
    log("[2] wipcas simulate (cvodes) ...")
    st_api, r = timed(lambda: simulate(sc), args.repeats)
    if r.message != "completed":
        raise RuntimeError(f"wipcas simulate did not complete: {r.message}")
    res["items"]["wipcas_cvodes"] = {"label": "wipcas simulate(), cvodes rtol 1e-6 atol 1e-8",
                                      "time": st_api,
                                      "note": "includes building ClosedLoop + integrator + diagnostics"}

    # --- agreement (asserted) ------------------------------------------------------
    if tb.shape != r.t.shape or np.max(np.abs(tb - r.t)) > 1e-9:
        raise AssertionError("baseline and wipcas output grids differ")
    dth = float(np.max(np.abs(Xb[:, 3] - r.columns["theta"])))
    # tight reference (one cvodes call over the whole grid, rtol 1e-10): informational
    tt = ca.SX.sym("t")
    XX = ca.SX.sym("X", X0.size)
    grid = list(r.t[1:])
    Fref = ca.integrator("Fref", "cvodes", {"x": XX, "t": tt, "ode": cl.rhs(tt, XX)}, 0.0, grid,
                         {"abstol": 1e-12, "reltol": 1e-10, "max_num_steps": 1000000})
    th_ref = np.concatenate([[X0[3]], np.array(Fref(x0=X0)["xf"])[3]])
    agreement = {
        "max_abs_dtheta_baseline_vs_wipcas": dth, "tol": AGREEMENT_TOL,
        "passed": dth <= AGREEMENT_TOL, "checked": True,
        "rhs_max_rel_err_vs_ClosedLoop_rhs": rhs_err,
        "tight_reference": "cvodes rtol 1e-10 atol 1e-12 on ClosedLoop.rhs, one call",
        "baseline_vs_tight_max_abs_dtheta": float(np.max(np.abs(Xb[:, 3] - th_ref))),
        "wipcas_vs_tight_max_abs_dtheta": float(np.max(np.abs(r.columns["theta"] - th_ref))),
    }
    res["agreement"] = agreement
    log(f"    max |dtheta| baseline vs wipcas = {dth:.3g} rad (tol {AGREEMENT_TOL:g})")
    assert dth <= AGREEMENT_TOL, (
        f"baseline does not reproduce wipcas: max |dtheta| = {dth:.3g} > {AGREEMENT_TOL:g}")

    # --- 2b. compiled variants ---------------------------------------------------
    dt = opts.dt_out
    n_grid = int(round(opts.t_end / dt))
    if args.quick:
        res["items"]["wipcas_cvodes_jit"] = {"label": "wipcas ClosedLoop + cvodes, jit rhs (-O2)",
                                             "skipped": "--quick"}
    else:
        log("[2b] wipcas ClosedLoop + cvodes with jit-compiled rhs ...")
        t0 = time.perf_counter()
        jit_F = {}

        def make_jit(n):
            if n not in jit_F:
                jit_F[n] = C.segment_integrator(cl, n, dt, "cvodes", opts.rtol, opts.atol,
                                                extra=C.JIT_OPTS)
            return jit_F[n]
        make_jit(min(n_grid, 50))
        build_s = time.perf_counter() - t0
        try:
            st_jit, Xj = timed(lambda: C.run_segmented(make_jit, X0, opts.t_end, dt), args.repeats)
            djit = float(np.max(np.abs(Xj[:, 3] - r.columns["theta"])))
            kept = st_jit["median"] < st_api["median"]
            res["items"]["wipcas_cvodes_jit"] = {
                "label": "wipcas ClosedLoop + cvodes, jit rhs (-O2), simulate()'s segment loop",
                "time": st_jit, "jit_build_s": build_s, "max_abs_dtheta_vs_api": djit,
                "kept": kept, "note": "integrator built once (not timed); no diagnostics pass"}
        except Exception as err:  # keep only if it works here
            res["items"]["wipcas_cvodes_jit"] = {"label": "wipcas cvodes jit", "error": str(err)[:300],
                                                 "kept": False}
    # diagnostic: what a non-stiff cvodes setting would give (needs a wipcas change)
    log("[2c] diagnostic: cvodes Adams + functional iteration (same segments) ...")
    ad = {}

    def make_adams(n):
        if n not in ad:
            ad[n] = C.segment_integrator(cl, n, dt, "cvodes", opts.rtol, opts.atol,
                                         extra={"linear_multistep_method": "adams",
                                                "nonlinear_solver_iteration": "functional"})
        return ad[n]
    st_ad, Xa = timed(lambda: C.run_segmented(make_adams, X0, opts.t_end, dt), args.repeats)
    res["items"]["diag_cvodes_adams"] = {
        "label": "diagnostic: ClosedLoop.rhs + cvodes adams/functional (not a SimOptions setting)",
        "time": st_ad, "max_abs_dtheta_vs_api": float(np.max(np.abs(Xa[:, 3] - r.columns["theta"]))),
        "note": "integrators built once (not timed)"}

    # --- 3. wipcas rk ----------------------------------------------------------------
    log("[3] wipcas simulate (rk, rk_step = 1 ms) ...")
    sc_rk = dataclasses.replace(sc, sim=dataclasses.replace(opts, integrator="rk", rk_step=1e-3))
    st_rk, rrk = timed(lambda: simulate(sc_rk), args.repeats)
    # effective step: compare with rk integrators that really step at 10 ms / 1 ms
    X10 = C.run_segmented(lambda n: C.segment_integrator(cl, n, dt, "rk", rk_step=dt), X0, opts.t_end, dt)
    F1 = {}

    def make_rk1(n):
        if n not in F1:
            F1[n] = C.segment_integrator(cl, n, dt, "rk", rk_step=1e-3)
        return F1[n]
    st_rk1, X1 = timed(lambda: C.run_segmented(make_rk1, X0, opts.t_end, dt), args.repeats)
    e10 = float(np.max(np.abs(rrk.columns["theta"] - X10[:, 3])))
    e1 = float(np.max(np.abs(rrk.columns["theta"] - X1[:, 3])))
    eff = "10 ms (= dt_out)" if e10 < e1 else "1 ms"
    res["items"]["wipcas_rk"] = {
        "label": "wipcas simulate(), SimOptions(integrator='rk', rk_step=1e-3)", "time": st_rk,
        "effective_step": eff, "max_abs_dtheta_vs_rk_10ms": e10, "max_abs_dtheta_vs_rk_1ms": e1,
        "note": ("CasADi 3.8 'number_of_finite_elements' counts steps over the whole segment grid; "
                 "wipcas passes dt_out/rk_step, so rk_step is not honoured") if e10 < e1 else ""}
    res["items"]["rk_1ms_true"] = {
        "label": "ClosedLoop.rhs + rk really at 1 ms (number_of_finite_elements fixed), segment loop",
        "time": st_rk1, "note": "integrators built once (not timed); what wipcas rk would cost when fixed"}
    return cl, X0, rrk


def section_c(sc, cl, X0, args, res, build):
    out = {}
    gen = ROOT / "generated" / "c"
    emb = ROOT / "embedded" / "host" / "wip_sim.c"
    ctrl_c, plant_step_c = gen / "wip_controller_step.c", gen / "wip_plant_step.c"
    # --- embedded closed loop (optional) -------------------------------------------
    # benchmarks/c/fw_loop.c = the loop of embedded/host/wip_sim.c without I/O, timed in C
    edir = ROOT / "embedded"
    need = [emb, ctrl_c, plant_step_c, gen / "wip_reference.c", edir / "wip_firmware.c",
            edir / "wip_firmware.h", edir / "host" / "plant_double.c",
            edir / "build" / "gen" / "wip_scenario.h"]
    missing = [str(p.relative_to(ROOT)) for p in need if not p.is_file()]
    if missing:
        out["embedded_loop"] = {"label": "embedded closed loop (wip_step + wip_plant_step, 1 kHz)",
                                "status": "not available", "missing": missing}
    else:
        try:
            exe = C.gcc([C_DIR / "fw_loop.c", edir / "wip_firmware.c", edir / "host" / "plant_double.c",
                         ctrl_c, gen / "wip_reference.c", plant_step_c], build / "fw_loop",
                        defines=["WIP_SINGLE=0"],
                        includes=[edir, edir / "host", edir / "qemu", gen, edir / "build" / "gen"])
            cmd = [str(exe), str(max(1, args.repeats) + 1)] + (["0.5"] if args.quick else [])
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            ms = [float(v) for v in re.findall(r"loop_ms ([0-9.]+)", p.stdout)][1:]  # first = warm-up
            fin = re.search(r"final theta (\S+) status (\S+)", p.stdout)
            out["embedded_loop"] = {
                "label": "embedded firmware API closed loop (double), 1 kHz, timed in C",
                "time": stats(ms, "ms") if ms else None, "exit_status": p.returncode,
                "final_theta": float(fin.group(1)) if fin else None,
                "status_name": fin.group(2) if fin else None,
                "note": "benchmarks/c/fw_loop.c: loop of embedded/host/wip_sim.c without CSV I/O"}
            if not ms:
                out["embedded_loop"]["status"] = "not available (run failed: " + p.stderr[-300:] + ")"
        except Exception as err:
            out["embedded_loop"] = {"label": "embedded closed loop", "status": "not available",
                                    "error": str(err)[:800]}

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
    # its interface (header): wip_controller_step(y[7], ref[7], a[100], dt) -> (tau[2], a_next[100])
    ref0 = np.array(sc.trajectory.function()(0.5)).ravel()
    if ctrl_c.is_file():
        try:
            out["controller_step"] = {
                "label": "generated/c/wip_controller_step.c, ns per call",
                "time": micro("wip_controller_step", [ctrl_c],
                              [*X0[:7], *ref0, *X0[7:], 1e-3], [gen]),
                "inputs": "y = initial state, ref = reference at t = 0.5 s, a = Theta-hat(0), dt = 1 ms"}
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


def section_batch(sc, X0, args, res):
    N = args.batch
    h = 1e-3
    t_end = sc.sim.t_end
    out_every = 0.1 if t_end >= 0.1 else t_end
    pv = sc.vehicle.as_vector()
    rng = np.random.default_rng(20150101)
    factors = rng.uniform(0.8, 1.2, (10, N))
    factors[9] = 1.0   # gravity is not uncertain
    P = pv[:, None] * factors
    Z0 = np.tile(np.concatenate([[0.0], X0])[:, None], (1, N))
    jit = not args.quick
    t0 = time.perf_counter()
    step = C.batch_step(sc, h, jit=jit)
    run1 = C.batch_run_function(step, t_end, h, out_every)
    build_s = time.perf_counter() - t0
    # sanity: nominal parameters reproduce the 1 ms RK4 of the fixed-parameter loop
    z_nom = np.array(run1(Z0[:, 0], pv))
    out = {"label": f"batch: {N} runs, +-20 % uniform mismatch of the 9 physical parameters "
                    f"(seed 20150101), RK4 1 ms, {t_end:g} s, output every {out_every:g} s",
           "N": N, "compiled": "jit -O2" if jit else "CasADi VM (--quick)", "build_s": build_s,
           "nominal_final_theta": float(z_nom[4, -1])}
    for mode, F in (("serial", run1.map(N)), ("thread2", run1.map(N, "thread", 2))):
        log(f"[5] batch {mode} ...")
        st, Z = timed(lambda: np.array(F(Z0, P)), max(1, args.repeats))
        thr = [N / s for s in st["samples"]]
        out[mode] = {"time": st, "runs_per_s": stats(thr, "runs/s")}
    n_out = Z.shape[1] // N            # map concatenates the runs horizontally
    final_theta = Z[4, n_out - 1::n_out]   # row 4 of Z = [t, X] is theta
    out["fell_or_nonfinite"] = int(np.sum(~np.isfinite(final_theta) | (np.abs(final_theta) >= np.pi / 2)))
    out["max_abs_final_theta"] = float(np.nanmax(np.abs(final_theta)))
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
    for k, v in it.items():
        if "time" in v and v["time"]:
            v["speedup_vs_baseline"] = ratio(base, v)
    wip = [k for k in ("wipcas_cvodes", "wipcas_cvodes_jit")
           if "time" in it.get(k, {}) and (k == "wipcas_cvodes" or it[k].get("kept"))]
    best = min(wip, key=lambda k: it[k]["time"]["median"])
    sp = it[best]["speedup_vs_baseline"]
    c = res["c"]
    emb = c["embedded_loop"].get("time")
    if emb and res["config"]["t_end"] != 20.0:
        emb = None  # the target is for the 20 s loop
    ctrl = c["controller_step"].get("time")
    b = res["batch"]
    bt = max(b["serial"]["runs_per_s"]["median"], b["thread2"]["runs_per_s"]["median"])
    res["targets"] = {
        "wipcas_speedup": {"goal": f">= {TARGETS['wipcas_speedup']:g}x", "value": sp, "item": best,
                           "status": target(sp, TARGETS["wipcas_speedup"], "higher")},
        "c_loop_ms": {"goal": f"<= {TARGETS['c_loop_ms']:g} ms",
                      "value": emb["median"] if emb else None,
                      "status": target(emb["median"] if emb else None, TARGETS["c_loop_ms"]),
                      "proxy_value": c.get("proxy_loop", {}).get("time", {}) and c["proxy_loop"]["time"]["median"]},
        "controller_step_ns": {"goal": f"<= {TARGETS['controller_step_ns']:g} ns",
                               "value": ctrl["median"] if ctrl else None,
                               "status": target(ctrl["median"] if ctrl else None, TARGETS["controller_step_ns"]),
                               "proxy_value": c.get("proxy_controller_step", {}).get("time", {}) and
                               c["proxy_controller_step"]["time"]["median"]},
        "batch_runs_per_s": {"goal": f">= {TARGETS['batch_runs_per_s']:g} runs/s", "value": bt,
                             "status": target(bt, TARGETS["batch_runs_per_s"], "higher")},
    }


def fmt_t(st):
    if not st:
        return "not available"
    u = st["unit"]
    if u == "s":
        return f"{st['min'] * 1e3:9.2f} {st['median'] * 1e3:9.2f} {st['max'] * 1e3:9.2f} ms"
    return f"{st['min']:9.2f} {st['median']:9.2f} {st['max']:9.2f} {u}"


def print_table(res):
    lines = ["", f"wipcas benchmarks  ({res['machine']['cpu_model']}, {res['machine']['cores']} cores, "
             f"load {res['machine']['load_avg_at_start']}, {res['machine']['date']}; shared machine)",
             f"{'item':58s} {'min':>9s} {'median':>9s} {'max':>9s}     x baseline"]
    for k, v in res["items"].items():
        if "time" in v:
            r = v.get("speedup_vs_baseline")
            extra = "" if k != "wipcas_cvodes_jit" else ("  (kept)" if v.get("kept") else "  (not kept: slower)")
            lines.append(f"{v['label'][:58]:58s} {fmt_t(v['time'])}  {r:8.2f}x{extra}" if r else
                         f"{v['label'][:58]:58s} {fmt_t(v['time'])}")
        else:
            lines.append(f"{v.get('label', k)[:58]:58s} {v.get('skipped') and 'skipped (' + v['skipped'] + ')' or v.get('error', '')}")
    for k, v in res["c"].items():
        lab = v.get("label", k)
        lines.append(f"{lab[:58]:58s} {fmt_t(v.get('time')) if v.get('time') else v.get('status') or ('skipped (' + v['skipped'] + ')' if 'skipped' in v else v.get('error', ''))}")
    b = res["batch"]
    for mode in ("serial", "thread2"):
        st = b[mode]["runs_per_s"]
        lines.append(f"{('batch ' + mode + ', N=' + str(b['N']) + ' (' + b['compiled'] + ')')[:58]:58s} "
                     f"{st['min']:9.1f} {st['median']:9.1f} {st['max']:9.1f} runs/s")
    a = res["agreement"]
    lines.append(f"agreement: max |dtheta| baseline vs wipcas = {a['max_abs_dtheta_baseline_vs_wipcas']:.3g} rad "
                 f"(tol {a['tol']:g}) -> {'PASSED' if a['passed'] else 'FAILED'}; vs tight reference: "
                 f"baseline {a['baseline_vs_tight_max_abs_dtheta']:.2g}, wipcas {a['wipcas_vs_tight_max_abs_dtheta']:.2g}")
    lines.append("targets:")
    for k, v in res["targets"].items():
        val = v["value"]
        extra = f" (proxy {v['proxy_value']:.3g})" if v.get("proxy_value") else ""
        lines.append(f"  {k:22s} goal {v['goal']:18s} value {('%.3g' % val) if val is not None else '-':>8s}"
                     f"{extra}  -> {v['status']}")
    print("\n".join(lines), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (t_end 0.5 s, N 4, 1 repeat, no jit)")
    ap.add_argument("--out", default="benchmarks/results.json")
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
                                                 "dt_out": sc.sim.dt_out, "scenario": sc.name},
           "items": {}}
    build = Path(__file__).resolve().parent / "build" / ("quick" if args.quick else "full")
    cl, X0, _ = section_baseline_and_wipcas(sc, args, res)
    log("[4] C ...")
    res["c"] = section_c(sc, cl, X0, args, res, build)
    res["batch"] = section_batch(sc, X0, args, res)
    summarise(res)
    print_table(res)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=float))
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
