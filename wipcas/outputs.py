"""A run directory: trajectory.csv, metrics.json, scenario.toml, claims.md, fig*.png.

    write_run(result, out_dir) -> metrics dict
    read_run(run_dir)          -> (columns, metrics)      (used by ``wipcas claims``)
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from . import claims as claims_mod
from .config import scenario_to_toml
from .figures import write_figures
from .metrics import compute_metrics
from .model import STATE_NAMES
from .trajectory import REF_NAMES

_ORDER = (("t",) + STATE_NAMES + REF_NAMES
          + ("x_e", "y_e", "phi_e", "v_c", "omega_c", "v_c_dot", "omega_c_dot", "e_v", "e_omega", "s",
             "u_theta", "u_v", "tau_v", "tau_omega", "tau_l", "tau_r"))


def csv_columns(columns: dict) -> list[str]:
    """Column order of trajectory.csv: t, states, references, errors, planner output,
    torques, estimates (fhat_*, ghat_*), true f_* and g_*, then anything else."""
    names = [n for n in _ORDER if n in columns]
    est = [n for n in columns if n.startswith(("fhat_", "ghat_"))]
    true = [n for n in columns if n.startswith(("f_", "g_"))]
    names += est + true
    return names + [n for n in columns if n not in names]


def write_csv(columns: dict, path: Path) -> None:
    names = csv_columns(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow([repr(float(x)) for x in row])


def read_csv(path: Path) -> dict:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    names, body = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    return {n: body[:, i] for i, n in enumerate(names)}


def write_run(result, out_dir) -> dict:
    """Write every output of ``result`` into ``out_dir`` (created); returns the metrics."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(result)
    write_csv(result.columns, out / "trajectory.csv")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "scenario.toml").write_text(scenario_to_toml(result.scenario))
    verdicts = claims_mod.evaluate(result.columns, metrics)
    (out / "claims.md").write_text(claims_mod.to_markdown([(metrics["scenario"], metrics, verdicts)]))
    write_figures(result.columns, metrics, out)
    return metrics


def read_run(run_dir) -> tuple[dict, dict]:
    d = Path(run_dir)
    for f in ("trajectory.csv", "metrics.json"):
        if not (d / f).is_file():
            raise FileNotFoundError(f"{d / f} is missing: is {d} a `wipcas sim` run directory?")
    return read_csv(d / "trajectory.csv"), json.loads((d / "metrics.json").read_text())


def summary_line(m: dict) -> str:
    settle = "never" if m["settle_time_s"] is None else f"{m['settle_time_s']:.2f} s"
    pk = m["peak_torque"]
    return (f"{m['scenario']} [{m['variant']}]: {m['message']}; settle {settle}; "
            f"max|theta| {m['max_abs_theta']:.3f} rad; peak torque L {pk['left']:.2f} / "
            f"R {pk['right']:.2f} N m; wall {m['wall_time_s']:.2f} s")
