"""The hardware-in-the-loop rehearsal of `make embedded` (issue 17, implementation = "qemu").

  python hil_check.py SCENARIO.toml --tau-max N*m [--t-end 0.5] [--budget 20000]

Runs the first --t-end seconds of SCENARIO with the float32 firmware on the Cortex-M4F under
QEMU, in lock-step with the host plant (wipcas.cgen.hil), and the same scenario with the
firmware on the host (implementation = "firmware"). Prints the outcome, the instructions
per wip_step on the target and max |dtheta| against the host run. Fails (exit 1) if the
outcomes differ, if an instruction count is 0 or over --budget (issue 16: 20,000 per step at
1 kHz), or if max |dtheta| exceeds 1e-5 rad.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

import wipcas.cgen.hil  # noqa: F401  (registers the QEMU driver)
import wipcas.cgen.sil  # noqa: F401
from wipcas.io.config import load_scenario
from wipcas.sim.run import simulate

DTHETA_TOL = 1e-5


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--tau-max", type=float, required=True)
    ap.add_argument("--t-end", type=float, default=0.5)
    ap.add_argument("--budget", type=int, default=20000)
    a = ap.parse_args(argv)
    sc = load_scenario(a.scenario)
    sc = replace(sc, sim=replace(sc.sim, t_end=a.t_end),
                 controller=replace(sc.controller, torque_limit=a.tau_max),
                 implementation="qemu", precision="single")
    t0 = time.perf_counter()
    q = simulate(sc)
    wall = time.perf_counter() - t0
    f = simulate(replace(sc, implementation="firmware"))
    mq, mf = q.metrics, f.metrics
    ins = mq["qemu_instructions_per_step"]
    n = min(len(q.t), len(f.t))
    dth = float(np.abs(q.columns["theta"][:n] - f.columns["theta"][:n]).max())
    print(f"hil: {sc.name}, {a.t_end:g} s at 1 kHz, float32 firmware on the Cortex-M4F (QEMU "
          f"mps2-an386, -icount shift=0) in lock-step with the host plant: {mq['outcome']} "
          f"(host firmware: {mf['outcome']}), {wall:.1f} s wall")
    print(f"hil: wip_step on the target: median {ins['median']:.0f}, max {ins['max']:.0f}, "
          f"min {ins['min']:.0f} instructions over {ins['n']} steps (resolution "
          f"{ins['instructions_per_tick']:g}); budget {a.budget:,}")
    print(f"hil: max |theta_qemu - theta_host| = {dth:.2g} rad (tol {DTHETA_TOL:g})")
    errors = []
    if mq["outcome"] != mf["outcome"]:
        errors.append(f"outcome {mq['outcome']} under QEMU, {mf['outcome']} on the host")
    if not (ins.get("n") and ins["min"] >= 1 and ins["max"] <= a.budget):
        errors.append(f"instructions per step not in [1, {a.budget}]: {ins}")
    if not dth <= DTHETA_TOL:
        errors.append(f"max |dtheta| = {dth:.3g} rad > {DTHETA_TOL:g}")
    for e in errors:
        print(f"hil: FAIL {e}", file=sys.stderr)
    if not errors:
        print("hil: ok")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
