"""Compare the host C closed loops with wipcas.sim.discrete.simulate_discrete.

  python compare_host.py SCENARIO.toml DOUBLE_CSV FLOAT_CSV [--tau-max N*m]

Double: every state within 1e-9 of the Python discrete loop (same CasADi step
functions, the same wip_config as `wipcas codegen`) over the whole run.  Float:
settles (|x_e|, |y_e| < 0.02 m, |phi_e|, |theta| < 0.02 rad over the last quarter
of the run); prints the largest float-vs-double deviation.  Exit status 1 on failure.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from wipcas.sim import discrete
from wipcas.cgen.config import firmware_config
from wipcas.io.config import load_scenario
from wipcas.sim.metrics import ANG_TOL as SETTLE_ANG
from wipcas.sim.metrics import POS_TOL as SETTLE_POS
from wipcas.model.exported import STATE_NAMES
from wipcas.control.planner import posture_error

DOUBLE_TOL = 1e-9
SETTLE_FRACTION = 0.75   # settled over t >= 0.75 t_end


def load(path):
    d = np.loadtxt(path, delimiter=",", skiprows=1)
    return d[:, 1], d[:, 2:9], d[:-1, 9:11], d[:, 11]


def tracking_errors(t, x, ref_fn):
    """Posture errors (19) from wipcas.control.planner, at every sample."""
    ref = np.array([np.asarray(ref_fn(tk)).ravel() for tk in t])
    err = np.array([[float(e) for e in posture_error(xk[0], xk[1], xk[2], rk[0], rk[1], rk[2])]
                    for xk, rk in zip(x, ref)])
    return err[:, 0], err[:, 1], err[:, 2]


def compare(scenario, double_csv, float_csv, tau_max=None, verbose=True):
    """Returns a dict of the measured numbers and a list of failures."""
    cfg = firmware_config(scenario, tau_max=tau_max)
    t_end = scenario.sim.t_end
    py = discrete.simulate_discrete(scenario, t_end=t_end, dt=cfg.dt, tau_max=cfg.tau_max)
    settle_t = SETTLE_FRACTION * t_end
    res, fails = {"scenario": scenario.name}, []
    t, xd, taud, std = load(double_csv)
    if xd.shape != py.x.shape or np.any(std != 0):
        fails.append(f"double run incomplete: {xd.shape} vs {py.x.shape}")
        return res, fails
    dev = np.abs(xd - py.x).max(axis=0)
    res["double_vs_python_max"] = float(dev.max())
    res["double_vs_python_tau_max"] = float(np.abs(taud - py.tau).max())
    if not dev.max() <= DOUBLE_TOL:
        fails.append(f"double C vs Python: max deviation {dev.max():.3g} > {DOUBLE_TOL:g}")
    t, xf, tauf, stf = load(float_csv)
    if xf.shape != py.x.shape or np.any(stf != 0):
        fails.append(f"float run incomplete: {xf.shape}")
        return res, fails
    devf = np.abs(xf - xd).max(axis=0)
    res["float_vs_double_max"] = float(devf.max())
    res["float_vs_double_per_state"] = dict(zip(STATE_NAMES, map(float, devf)))
    res["float_vs_double_tau_max"] = float(np.abs(tauf - taud).max())
    late = t >= settle_t
    x_e, y_e, phi_e = tracking_errors(t[late], xf[late], discrete.reference_function(scenario))
    settle = {"x_e": np.abs(x_e).max(), "y_e": np.abs(y_e).max(),
              "phi_e": np.abs(phi_e).max(), "theta": np.abs(xf[late, 3]).max()}
    res["float_settle"] = {k: float(v) for k, v in settle.items()}
    for k, v in settle.items():
        lim = SETTLE_POS if k in ("x_e", "y_e") else SETTLE_ANG
        if not v < lim:
            fails.append(f"float run not settled: max |{k}| = {v:.3g} >= {lim} for t >= {settle_t:g} s")
    if verbose:
        print(f"{scenario.name}: double C vs Python simulate_discrete: max |x - x_py| = {res['double_vs_python_max']:.3g} "
              f"(tol {DOUBLE_TOL:g}), max |tau - tau_py| = {res['double_vs_python_tau_max']:.3g}")
        print("float C vs double C: max |dx| = " + ", ".join(f"{k} {v:.2g}" for k, v in
              res["float_vs_double_per_state"].items()) + f"; tau {res['float_vs_double_tau_max']:.2g}")
        print(f"float C, t >= {settle_t:g} s: " + ", ".join(f"max |{k}| = {v:.2g}" for k, v in settle.items()))
        print("compare_host: " + ("ok" if not fails else "FAIL\n  " + "\n  ".join(fails)))
    return res, fails


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("double_csv")
    ap.add_argument("float_csv")
    ap.add_argument("--tau-max", type=float, default=None)
    a = ap.parse_args(argv)
    _, fails = compare(load_scenario(a.scenario), a.double_csv, a.float_csv, a.tau_max)
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
