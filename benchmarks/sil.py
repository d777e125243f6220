"""Issue 17 measurements: the firmware in the loop (docs/firmware-in-the-loop.md).

    python -m benchmarks.sil [--mc N] [--workers 2] [--vehicles A.toml B.toml ...]
                             [--out benchmarks/sil_results.json]

1. equality: double firmware in the loop vs ``simulate_discrete`` over t_end = 20 s
   (paper, tau_max 50 N m; heavy_short_tuned, its 10 N m): max |dx|, max |dtau| (0 = bit for bit)
2. float32 vs double firmware: max |dtheta|, max |dtau|, settle-time difference, on the
   paper scenario and each tuned vehicle given
3. cost per run (warm: library compiled and loaded, closed loop built; median of --repeats):
   model (continuous loop, compiled rk), model in the sampled loop (Python), firmware
   double / float32 (C loop, one ctypes call), firmware float32 through the Python loop
4. Monte Carlo of scenarios/robust.toml (the first --mc runs, seed 0): success rate and
   Wilson interval for model, firmware double and firmware float32; the runs whose outcome
   differs between them, with both outcomes and the measured numbers
Nothing here is asserted (the checks are tests/test_sil.py); the numbers are written to --out.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import wipcas.cgen.sil  # noqa: F401  (registers the firmware writer)
from wipcas.io.config import load_scenario
from wipcas.sim import discrete, sampled
from wipcas.sim.run import simulate
from wipcas.sim.scenario import Scenario
from wipcas.studies.backends import make_backend
from wipcas.studies.montecarlo import run_study, study_spec
from wipcas.studies.stats import summarise

ROOT = Path(__file__).resolve().parent.parent


def fw(sc: Scenario, tau_max: float, precision: str) -> Scenario:
    return replace(sc, controller=replace(sc.controller, torque_limit=tau_max),
                   implementation="firmware", precision=precision)


def equality(sc, tau_max):
    r = simulate(fw(sc, tau_max, "double"))
    d = discrete.simulate_discrete(sc, t_end=sc.sim.t_end, tau_max=tau_max)
    m = int(round(sc.sim.dt_out / discrete.DT))
    tau = np.column_stack([r.columns["tau_l"], r.columns["tau_r"]])[:-1]
    return {"scenario": sc.name, "tau_max": tau_max, "samples": len(d.tau),
            "max_abs_dx": float(np.abs(r.states - d.x[::m]).max()),
            "max_abs_dtau": float(np.abs(tau - d.tau[::m]).max()),
            "bit_for_bit": bool(np.array_equal(r.states, d.x[::m]) and np.array_equal(tau, d.tau[::m]))}


def float_vs_double(sc, tau_max):
    s, d = simulate(fw(sc, tau_max, "single")), simulate(fw(sc, tau_max, "double"))
    ms, md = s.metrics, d.metrics
    n = min(len(s.t), len(d.t))
    st_s, st_d = ms["settle_time_s"], md["settle_time_s"]
    return {"scenario": sc.name, "tau_max": tau_max, "outcome_single": ms["outcome"],
            "outcome_double": md["outcome"],
            "max_abs_dtheta_rad": float(np.abs(s.columns["theta"][:n] - d.columns["theta"][:n]).max()),
            "max_abs_dtau_Nm": float(max(np.abs(s.columns[k][:n] - d.columns[k][:n]).max()
                                         for k in ("tau_l", "tau_r"))),
            "max_abs_dx_m": float(max(np.abs(s.columns[k][:n] - d.columns[k][:n]).max()
                                      for k in ("x", "y"))),
            "settle_single_s": st_s, "settle_double_s": st_d,
            "settle_diff_s": None if st_s is None or st_d is None else st_s - st_d,
            "n_saturated": [ms["n_saturated"], md["n_saturated"]],
            "n_status": [ms["n_status"], md["n_status"]]}


def timed(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "n": repeats}


def cost(sc, tau_max, repeats):
    model = replace(sc, controller=replace(sc.controller, torque_limit=tau_max))
    out = {"what": "one 20 s run of the paper scenario, warm (compiled and loaded; graphs "
                   "built), outputs on the 10 ms grid with metrics; median of repeats"}
    out["model_continuous_rk"] = timed(lambda: simulate(model).metrics, repeats)
    out["firmware_double_c_loop"] = timed(lambda: simulate(fw(sc, tau_max, "double")).metrics, repeats)
    out["firmware_single_c_loop"] = timed(lambda: simulate(fw(sc, tau_max, "single")).metrics, repeats)
    f = fw(sc, tau_max, "single")
    out["firmware_single_c_loop_study_row"] = timed(   # what a study's worker does per run
        lambda: sampled.simulate_sampled(f, diagnostics=False).metrics, repeats)
    out["firmware_single_python_loop"] = timed(
        lambda: sampled.simulate_sampled(f, python_loop=True).metrics, 1)
    out["model_sampled_python_loop"] = timed(
        lambda: sampled.simulate_sampled(f, sampled.ModelImplementation(f)).metrics, 1)
    # the C loop alone (no diagnostics): wip_sil_run over 20,000 samples
    impl = sampled.FirmwareImplementation(f)
    loop = sampled._loop(f)

    def c_only():
        impl.reset()
        impl.run(loop)
    out["wip_sil_run_only_single"] = timed(c_only, repeats)
    base = out["model_continuous_rk"]["median_s"]
    out["ratio_vs_model"] = {k: v["median_s"] / base for k, v in out.items()
                             if isinstance(v, dict) and "median_s" in v}
    return out


def montecarlo(n, workers):
    robust = load_scenario(ROOT / "scenarios" / "robust.toml")
    res, rows_by = {}, {}
    for label, sc in (("model", robust), ("firmware_double", replace(robust, implementation="firmware",
                                                                     precision="double")),
                      ("firmware_single", replace(robust, implementation="firmware",
                                                  precision="single"))):
        spec = study_spec(sc, n, None)
        backend = make_backend(workers, None, None)
        try:
            t = time.perf_counter()
            rows, wall = run_study(sc, spec, backend, quiet=True)
            wall_total = time.perf_counter() - t
        finally:
            backend.close()
        s = summarise(rows, wall, backend.name)
        res[label] = {k: s[k] for k in ("n", "n_settled", "n_completed", "n_fell", "n_diverged",
                                        "n_firmware_fault", "success_rate", "success_ci95",
                                        "settle_time_s", "wall_time_s")}
        res[label]["wall_total_s"] = wall_total
        res[label]["n_saturated_total"] = int(sum(r["n_saturated"] for r in rows))
        res[label]["n_status_total"] = int(sum(r["n_status"] for r in rows))
        rows_by[label] = rows
    differ = []
    for i in range(n):
        outs = {k: rows_by[k][i]["outcome"] for k in rows_by}
        if len(set(outs.values())) > 1:
            differ.append({"run": i, **{k: {c: rows_by[k][i][c] for c in
                                            ("outcome", "settle_time_s", "t_fall_s", "max_abs_theta",
                                             "final_position_error", "n_saturated", "n_status")}
                                        for k in rows_by},
                           "point": {k: v for k, v in rows_by["model"][i].items()
                                     if k in ("m_p", "l", "J_c")}})
    res["differing_runs"] = differ
    # settle-time differences where all three settled
    both = [i for i in range(n) if all(rows_by[k][i]["outcome"] == "settled" for k in rows_by)]
    for a, b in (("firmware_single", "firmware_double"), ("firmware_double", "model")):
        d = [abs(rows_by[a][i]["settle_time_s"] - rows_by[b][i]["settle_time_s"]) for i in both]
        res[f"settle_abs_diff_{a}_vs_{b}"] = {"max_s": max(d) if d else None,
                                              "median_s": statistics.median(d) if d else None,
                                              "n": len(d),
                                              "n_over_0.1_s": sum(x > 0.1 for x in d)}
        big = sorted(zip(d, both), reverse=True)[:8]
        res[f"settle_largest_diff_{a}_vs_{b}"] = [
            {"run": i, "diff_s": x, a: rows_by[a][i]["settle_time_s"], b: rows_by[b][i]["settle_time_s"],
             "final_position_error": [rows_by[a][i]["final_position_error"],
                                      rows_by[b][i]["final_position_error"]]} for x, i in big]
    return res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--vehicles", nargs="*", default=[])
    ap.add_argument("--skip", nargs="*", default=[], help="sections to skip: eq fl cost mc")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "sil_results.json"))
    a = ap.parse_args(argv)
    paper = Scenario.paper("corrected")
    user = load_scenario(ROOT / "scenarios" / "vehicles" / "heavy_short_tuned.toml")
    out = {}
    if "eq" not in a.skip:
        out["equality"] = [equality(paper, 50.0), equality(user, user.controller.torque_limit)]
        print(json.dumps(out["equality"], indent=1), flush=True)
    if "fl" not in a.skip:
        cases = [(paper, 50.0), (user, user.controller.torque_limit)]
        for path in a.vehicles:
            path, _, lim = path.partition("@")
            sc = load_scenario(path)
            cases.append((sc, float(lim) if lim else sc.controller.torque_limit))
        out["float_vs_double"] = [float_vs_double(sc, lim) for sc, lim in cases]
        print(json.dumps(out["float_vs_double"], indent=1), flush=True)
    if "cost" not in a.skip:
        out["cost"] = cost(paper, 50.0, a.repeats)
        print(json.dumps(out["cost"], indent=1), flush=True)
    if "mc" not in a.skip:
        out["montecarlo"] = montecarlo(a.mc, a.workers)
        print(json.dumps(out["montecarlo"], indent=1), flush=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
