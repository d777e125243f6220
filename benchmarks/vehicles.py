"""`wipcas tune` on the vehicles of scenarios/vehicles/ (and the paper's), on a line and on a
circle, in each actuation mode, with the corrected and the lqr variant: the table of README
"Gains for your vehicle".

    python -m benchmarks.vehicles [--out DIR] [--mismatch]      (make tune-vehicles)

Writes DIR/<vehicle>_<actuation>_<trajectory>.toml (the tuned scenarios) and DIR/table.md,
and prints the table.  Exit status 1 if any combination does not settle.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from wipcas.model import exported as model
from wipcas.design import tune
from wipcas.io.tuned import tuned_toml
from wipcas.sim.run import simulate
from wipcas.io.config import load_scenario
from wipcas.sim.metrics import compute_metrics
from wipcas.model.exported import Actuation
from wipcas.io.rundir import write_text_atomic
from wipcas.sim.scenario import Scenario
from wipcas.control.trajectory import make_trajectory

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = ROOT / "scenarios" / "vehicles"
#: circle (radius m, omega rad/s) per vehicle, at about the speed of its line
CIRCLES = {"paper": (2.0, 0.5), "heavy_short": (2.0, 0.5), "transporter": (3.0, 0.5),
           "desktop": (0.5, 0.5)}


def _actuations() -> list[Actuation]:
    """Every actuation whose generated model exists in this checkout (others are skipped, said)."""
    out = []
    for act in Actuation:
        try:
            model.subsystems("derived", act)
            out.append(act)
        except ValueError as err:
            print(f"skipping actuation {act.value!r}: {err}", file=sys.stderr)
    return out


def _with_actuation(sc: Scenario, act: Actuation) -> Scenario:
    ctrl = dataclasses.replace(sc.controller, actuation=act)
    return dataclasses.replace(sc, actuation=act, controller=ctrl)


def bases() -> dict[str, Scenario]:
    out = {"paper": dataclasses.replace(
        Scenario.paper(), name="paper",
        trajectory=make_trajectory("line", speed=1.0, heading=0.0),
        sim=dataclasses.replace(Scenario.paper().sim, t_end=10.0))}
    for name in CIRCLES:
        if name != "paper":
            out[name] = load_scenario(VEHICLES / f"{name}.toml", require_gains=False)
    return out


def mismatch_factors() -> dict[str, float]:
    """nominal/true of scenarios/mismatch.toml (the paper vehicle, +-20 % alternating)."""
    sc = load_scenario(ROOT / "scenarios" / "mismatch.toml")
    true, nom = sc.vehicle.as_dict(), sc.controller.nominal.as_dict()
    return {k: nom[k] / true[k] for k in true}


def _mismatched(sc: Scenario, factors: dict[str, float]) -> Scenario:
    nom = sc.vehicle.replace(**{k: getattr(sc.vehicle, k) * f for k, f in factors.items()})
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, nominal=nom))


def run(out_dir: Path, variants=("corrected", "lqr"), mismatch: bool = False) -> list[dict]:
    """Every combination; with ``mismatch`` the nominal model (what the gains are designed
    on and what the controller believes) is off by the factors of scenarios/mismatch.toml."""
    rows = []
    factors = mismatch_factors() if mismatch else None
    actuations = _actuations()
    for name, base in bases().items():
        R, w = CIRCLES[name]
        trajs = {"line": base.trajectory, "circle": make_trajectory("circle", radius=R, omega=w)}
        for act in actuations:
            act_name = act.value
            for tname, traj, variant in [(t, tr, v) for t, tr in trajs.items() for v in variants]:
                sc = _with_actuation(dataclasses.replace(
                    base, trajectory=traj, name=f"{name}_{act_name}_{tname}_{variant}"), act)
                if factors:
                    sc = dataclasses.replace(_mismatched(sc, factors), name=sc.name + "_mismatch")
                d = tune.design_for(sc, variant=variant)
                tuned = tune.tuned_scenario(sc, d.gains, variant)
                m = compute_metrics(simulate(tuned))
                write_text_atomic(out_dir / f"{sc.name}.toml",
                                  tuned_toml(tuned, d, m, source=f"benchmarks/vehicles.py:{sc.name}"),
                                  "toml", "tune-vehicles")
                rows.append({"vehicle": name, "actuation": act_name, "trajectory": tname,
                             "variant": variant,
                             "omega0": d.linearisation.omega0, "outcome": m["outcome"],
                             "settle": m["settle_time_s"], "max_theta": m["max_abs_theta"],
                             "peak_torque": max(m["peak_torque"].values())})
                print(_row(rows[-1]), flush=True)
    return rows


HEADER = ("| vehicle | actuation | trajectory | variant | ω0 (1/s) | outcome | settle (s) "
          "| max abs θ (rad) | peak torque (N·m) |\n|---|---|---|---|---|---|---|---|---|")


def _row(r: dict) -> str:
    settle = "—" if r["settle"] is None else f"{r['settle']:.2f}"
    return (f"| {r['vehicle']} | {r['actuation']} | {r['trajectory']} | {r['variant']} | {r['omega0']:.2f} | "
            f"{r['outcome']} | {settle} | {r['max_theta']:.3f} | {r['peak_torque']:.3g} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "out" / "vehicles"))
    ap.add_argument("--variants", default="corrected,lqr", help="comma-separated (default corrected,lqr)")
    ap.add_argument("--mismatch", action="store_true",
                    help="design on a nominal model off by the factors of scenarios/mismatch.toml")
    args = ap.parse_args(argv)
    out = Path(args.out)
    print(HEADER)
    rows = run(out, tuple(v.strip() for v in args.variants.split(",")), args.mismatch)
    table = HEADER + "\n" + "\n".join(_row(r) for r in rows) + "\n"
    write_text_atomic(out / "table.md", table, "md", "tune-vehicles")
    return 0 if all(r["outcome"] == "settled" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
