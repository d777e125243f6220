"""Residual figures of ``wipcas identify``: per logged column, measured and fitted against
time (one panel) and their difference (a second panel).  Bare matplotlib Figures (no
backend chosen here), PNG at :data:`wipcas.plots.figures.DPI`."""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

UNITS = {"x": "m", "y": "m", "phi": "rad", "theta": "rad", "v": "m/s", "omega": "rad/s",
         "theta_dot": "rad/s"}


def residual_figure(name: str, t, measured, fitted, segment_starts=()) -> Figure:
    """Measured vs fitted ``name`` over ``t`` and the residual; vertical ticks mark the
    shooting segments' starts (where the fit restarts from an estimated state)."""
    t, y, f = (np.asarray(a, dtype=float) for a in (t, measured, fitted))
    unit = UNITS.get(name, "")
    fig = Figure(figsize=(8, 5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, y, ".", ms=2, color="0.5", label="measured")
    ax1.plot(t, f, "-", lw=1, color="C0", label="fitted")
    ax1.set_ylabel(f"{name} [{unit}]")
    ax1.legend(loc="upper right")
    ax2.plot(t, y - f, ".", ms=2, color="C3")
    ax2.axhline(0.0, color="0.3", lw=0.5)
    for ts in segment_starts:
        ax2.axvline(ts, color="0.85", lw=0.5, zorder=0)
    ax2.set_ylabel(f"residual [{unit}]")
    ax2.set_xlabel("t [s]")
    rms = float(np.sqrt(np.mean((y - f) ** 2))) if y.size else float("nan")
    ax1.set_title(f"{name}: measured vs fitted (RMS residual {rms:.3g} {unit})")
    fig.tight_layout()
    return fig
