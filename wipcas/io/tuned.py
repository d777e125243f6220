"""The file `wipcas tune` writes: the tuned scenario as TOML, headed by how its gains were
designed (:mod:`wipcas.design.tune`) and verified."""
from __future__ import annotations

from wipcas.design.tune import Design, format_poles
from wipcas.io.config import scenario_to_toml


def tuned_toml(tuned, d: Design, metrics: dict, source: str) -> str:
    """TOML of the tuned scenario, headed by how its gains were made and verified."""
    lin = d.linearisation
    head = [
        f"# [controller] gains designed by `wipcas tune --config {source}` for this vehicle:",
        f"# {d.method} on the nominal model linearised upright (omega0 = {lin.omega0:.6g} 1/s,",
        f"# v_ref = {d.v_ref:.6g} m/s); requested poles (1/s):",
        *(f"#   {k}: {format_poles(v)}" for k, v in d.requested.items()),
        (f"# Verified by simulation: settled at t = {metrics['settle_time_s']:.4g} s, "
         f"max|theta| = {metrics['max_abs_theta']:.4g} rad." if metrics["outcome"] == "settled" else
         f"# NOT verified: the simulation {metrics['outcome']} ({metrics['message']})."),
    ]
    return "\n".join(head) + "\n" + scenario_to_toml(tuned)
