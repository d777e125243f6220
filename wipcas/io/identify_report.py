"""The report of ``wipcas identify``: identify.md and the residual figures."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wipcas.analysis import identify as idf
from wipcas.model.motors import MOTOR_PARAM_NAMES
from wipcas.io.outdir import header
from wipcas.plots.figures import DPI
from wipcas.plots.identify import residual_figure


def write_residual_figures(result, out_dir: Path) -> list[Path]:
    """``residual_<column>.png`` per logged column into ``out_dir``."""
    prob = result.problem
    starts = prob.T[::prob.L]
    paths = []
    for i, c in enumerate(prob.columns):
        fig = residual_figure(c, prob.T, prob.Y[i], result.fitted[i], starts)
        p = Path(out_dir) / f"residual_{c}.png"
        fig.savefig(p, dpi=DPI)
        paths.append(p)
    return paths


def _g(x) -> str:
    return "inf" if not math.isfinite(x) else f"{x:.4g}"


def _sensors(spec, prob) -> str:
    """The sensor and motor models the fit used (raw columns), as a sentence."""
    parts = []
    if any(c in idf.IMU_COLUMNS for c in prob.columns):
        parts.append(f"IMU outputs through `wip_imu` at h = {spec.imu_height:g} m")
    if any(c in idf.ENCODER_COLUMNS for c in prob.columns):
        parts.append(f"encoder counts as angles (integrated `wip_encoders`, {spec.encoder_cpr:g} "
                     "counts per revolution, quantisation noise as the floor)")
    if prob.drive == idf.DUTY:
        parts.append("torques from the DC motor model at the logged duty ("
                     + ", ".join(f"{k} = {v:g}" for k, v in zip(MOTOR_PARAM_NAMES,
                                                                 spec.motors.as_vector())) + ")")
    return ("  Raw columns: " + "; ".join(parts) + ".") if parts else ""


def identify_markdown(scenario, result, logs, args) -> str:
    """identify.md: logs, identifiability (singular values, directions), the fit, the values
    with standard errors and intervals, the noise, and what to do about what is missing."""
    prob, spec = result.problem, result.spec
    lines = [header("md", "identify"), "", f"# Identification of `{scenario.name}`", "",
             f"Command: `wipcas identify --config {args.config} "
             + " ".join(f"--log {p}" for p in args.log) + f" --out {args.out}`", "",
             "## Logs", "", "| log | samples | duration (s) | columns |", "|---|---|---|---|"]
    for lg in logs:
        lines.append(f"| {lg.source} | {lg.t.size} | {lg.duration:.4g} | {', '.join(lg.columns)} |")
    lines += ["", f"Model: `wip_plant` ({spec.variant.value}, {spec.actuation.value} actuation), "
              f"{spec.substeps} RK4 steps per sample interval, logged torques held.  Multiple "
              f"shooting: {prob.S} segments of {prob.L} samples ({spec.segment_s:g} s), each from "
              f"an estimated start ({', '.join(prob.starts)}); {prob.unused} trailing samples "
              "unused.  Free parameters on a log scale, p = guess * exp(q)." + _sensors(spec, prob),
              "",
              "## Identifiability", "",
              "Fisher information of q (segment starts eliminated) at the guess and at the optimum; "
              f"a direction with a standard deviation above {idf.REL_STD_LIMIT:g} (log units, "
              "i.e. relative) is not identifiable.", "",
              "| | singular values | sd of each direction |", "|---|---|---|"]
    for name, ide in (("at the guess", result.prior), ("at the optimum", result.posterior)):
        lines.append(f"| {name} | {', '.join(_g(v) for v in ide.singular_values)} | "
                     f"{', '.join(_g(v) for v in ide.std)} |")
    lines += ["", "Directions at the optimum (weights of log p_i, strongest first):", ""]
    for k in range(len(spec.free)):
        tag = " — **not identifiable**" if k in result.posterior.unidentifiable else ""
        lines.append(f"- {result.posterior.describe(k)} (sd {_g(result.posterior.std[k])}){tag}")
    adv = idf.advice(result.posterior, prob.columns) + [
        a for a in idf.advice(result.prior, prob.columns) if a not in idf.advice(result.posterior, prob.columns)]
    if adv:
        lines += ["", "Not identifiable from these logs:", ""] + [f"- {a}" for a in adv]
    lines += ["", "## Fit", "", f"IPOPT: {result.status}, {result.iterations} iterations.", "",
              "| column | noise sd (from residuals) | RMS residual at the guess | at the optimum |",
              "|---|---|---|---|"]
    for i, c in enumerate(prob.columns):
        lines.append(f"| {c} | {_g(result.sigma[i])} | {_g(result.rms0[i])} | {_g(result.rms[i])} |")
    lines += ["", "## Parameters", "",
              "| parameter | guess | identified | standard error | 95 % interval | [montecarlo] vary |",
              "|---|---|---|---|---|---|"]
    vary = result.vary()
    for row in result.table():
        w = (f"{vary[row['name']]:.3g}" if row["name"] in vary
             else "— (a sensor or motor constant, not in [vehicle])")
        if row["reported"]:
            lines.append(f"| {row['name']} | {row['guess']:.6g} | {row['value']:.6g} | "
                         f"{row['se']:.3g} | {row['lo']:.6g} .. {row['hi']:.6g} | {w} |")
        else:
            lines.append(f"| {row['name']} | {row['guess']:.6g} | not identifiable | — | — | "
                         f"{w} (guess kept) |")
    lines += ["", "Residual figures: " + ", ".join(f"`residual_{c}.png`" for c in prob.columns), ""]
    return "\n".join(lines)
