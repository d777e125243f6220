"""Statistics of a batch of runs: the Wilson interval and the summary of ``wipcas mc``.

A run is a *success* when its outcome is ``settled`` (docs/core.md): it reached the
settling band of :mod:`wipcas.sim.metrics` and stayed there to the end of the run.
"""
from __future__ import annotations

import math

import numpy as np

from wipcas.sim.outcome import OUTCOMES

#: Two-sided 95 % standard-normal quantile.
Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (Wilson 1927) for k successes in n trials."""
    if isinstance(k, bool) or isinstance(n, bool) or n < 1 or not 0 <= k <= n:
        raise ValueError(f"wilson_interval(k={k!r}, n={n!r}): need integers 0 <= k <= n, n >= 1")
    p = k / n
    z2n = z * z / n
    centre = (p + z2n / 2) / (1 + z2n)
    half = z / (1 + z2n) * math.sqrt(p * (1 - p) / n + z2n / (4 * n))
    # exact at the ends (k = 0: lo = 0; k = n: hi = 1), where rounding would miss them
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def _percentiles(x) -> dict:
    if len(x) == 0:
        return {"p50": None, "p90": None, "max": None}
    a = np.asarray(x, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "max": float(a.max())}


def partial_fields(n_done: int, n_planned: int, why: str) -> dict:
    """What marks a study as *partial* (its backend lost its workers): summary.json's
    ``partial``, ``n_planned``, ``n_done``, ``n_missing`` and a one-line ``note``."""
    return {"partial": True, "n_planned": n_planned, "n_done": n_done,
            "n_missing": n_planned - n_done,
            "note": f"PARTIAL STUDY: {n_done} of {n_planned} runs finished, "
                    f"{n_planned - n_done} missing ({why}); the statistics cover only the "
                    "runs finished and are not those of the whole study"}


def summarise(rows: list[dict], wall_time_s: float, backend: str,
              partial: dict | None = None) -> dict:
    """summary.json of ``wipcas mc`` for the rows of runs.csv (``partial``: the
    :func:`partial_fields` of an incomplete study, which may have no rows at all)."""
    n = len(rows)
    counts = {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES}
    lo, hi = wilson_interval(counts["settled"], n) if n else (None, None)
    settle = [r["settle_time_s"] for r in rows if r["outcome"] == "settled"]
    head = {"partial": False} if partial is None else dict(partial)
    return {
        **head,
        "n": n,
        "n_settled": counts["settled"],
        "n_completed": counts["completed"],
        "n_fell": counts["fell"],
        "n_diverged": counts["diverged"],
        "n_firmware_fault": counts["firmware_fault"],
        "success": "outcome == settled",
        "success_rate": counts["settled"] / n if n else None,
        "success_ci95": [lo, hi] if n else None,
        "settle_time_s": _percentiles(settle),
        "wall_time_s": wall_time_s,
        "runs_per_s": n / wall_time_s if wall_time_s > 0 else None,
        "backend": backend,
    }


def summary_text(s: dict) -> str:
    """The one-line summary ``wipcas mc`` prints (complete studies)."""
    st = s["settle_time_s"]
    fmt = (lambda v: "-" if v is None else f"{v:.2f}")
    rps = "-" if s["runs_per_s"] is None else f"{s['runs_per_s']:.1f}"
    return (f"{s['n']} runs: {s['n_settled']} settled, {s['n_completed']} completed without "
            f"settling, {s['n_fell']} fell, {s['n_diverged']} diverged"
            + (f", {s['n_firmware_fault']} firmware faults" if s.get("n_firmware_fault") else "")
            + "; success rate "
            f"{100 * s['success_rate']:.1f} % (95 % Wilson interval {100 * s['success_ci95'][0]:.1f}"
            f"-{100 * s['success_ci95'][1]:.1f} %); settle time p50 {fmt(st['p50'])} s, "
            f"p90 {fmt(st['p90'])} s, max {fmt(st['max'])} s; wall {s['wall_time_s']:.2f} s "
            f"({rps} runs/s, {s['backend']})")
