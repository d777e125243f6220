"""Figures of ``wipcas mc`` (settle-time histogram, outcome against each varied quantity)
and ``wipcas roa`` (heat maps of outcome and settle time).  matplotlib, Agg backend."""
from __future__ import annotations

from pathlib import Path

from wipcas.base.interrupt import deferred

with deferred():        # matplotlib's extension modules: a signal waits for their import's end
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from wipcas.plots.figures import DPI      # 200 dpi, as the run figures
import numpy as np  # noqa: E402

from wipcas.sim.outcome import OUTCOMES  # noqa: E402
#: units of the quantities a study varies: vehicle parameters (true vehicle) and initial state
UNITS = {"m_p": "kg", "m_c": "kg", "m_w": "kg", "J_w": "kg m^2", "J_phi": "kg m^2",
         "J_c": "kg m^2", "r": "m", "l": "m", "d": "m", "g": "m/s^2",
         "x_e": "m", "y_e": "m", "phi_e": "rad", "theta": "rad", "v": "m/s", "omega": "rad/s",
         "theta_dot": "rad/s",
         # issue 16: the true motors and the sensors
         "motors.R": "ohm", "motors.k_t": "N m/A", "motors.N": "1", "motors.eta": "1",
         "motors.V_bat": "V", "motors.i_max": "A", "motors.b": "N m s/rad", "motors.tau_c": "N m",
         "motors.w_c": "rad/s", "sensors.imu_height": "m", "sensors.gyro_noise": "rad/s",
         "sensors.gyro_noise_density": "rad/s/sqrt(Hz)", "sensors.accel_noise": "m/s^2",
         "sensors.accel_noise_density": "m/s^2/sqrt(Hz)", "sensors.gyro_bias_walk": "rad/s/sqrt(s)",
         "sensors.gyro_range": "rad/s", "sensors.accel_range": "m/s^2",
         **{f"sensors.gyro_bias_{c}": "rad/s" for c in "xyz"},
         **{f"sensors.accel_bias_{c}": "m/s^2" for c in "xyz"}}


def axis_label(name: str) -> str:
    """``name (unit)`` for a varied quantity: every parameter axis carries its unit."""
    unit = UNITS.get(name)
    if unit is None:
        raise KeyError(f"no unit for the varied quantity {name!r}; add it to UNITS")
    where = "initial " if name in ("x_e", "y_e", "phi_e", "theta", "v", "omega", "theta_dot") else ""
    return f"{where}{name} ({unit})"


COLOURS = {"settled": "tab:green", "completed": "tab:orange", "fell": "tab:red", "diverged": "black",
           "firmware_fault": "tab:purple"}


def settle_histogram(rows: list[dict], title: str, path: Path) -> None:
    """``settle_time_hist.png``: histogram of the settle times of the settled runs, with
    the count of each outcome in the title; written to ``path``."""
    st = [r["settle_time_s"] for r in rows if r["outcome"] == "settled"]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    if st:
        ax.hist(st, bins=min(40, max(5, len(st) // 10)), color=COLOURS["settled"], alpha=0.8)
    else:
        ax.text(0.5, 0.5, "no run settled", ha="center", va="center", transform=ax.transAxes)
    counts = ", ".join(f"{o} {sum(r['outcome'] == o for r in rows)}" for o in OUTCOMES)
    ax.set(xlabel="settle time (s)", ylabel="runs", title=f"{title}\n{counts}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def outcome_scatter(rows: list[dict], names: list[str], title: str, path: Path) -> None:
    """One panel per varied quantity: its value against the settle time, coloured by
    outcome; runs without a settle time are drawn above the settled ones."""
    n = max(1, len(names))
    cols = min(3, n)
    nrows = -(-n // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.4 * nrows), squeeze=False)
    st = [r["settle_time_s"] for r in rows if r["settle_time_s"] is not None]
    top = (max(st) if st else 1.0) * 1.1 + 0.5
    for ax, name in zip(axes.flat, names):
        for o in OUTCOMES:
            sel = [r for r in rows if r["outcome"] == o]
            if not sel:
                continue
            y = [r["settle_time_s"] if o == "settled" else top * (1 + 0.05 * OUTCOMES.index(o))
                 for r in sel]
            ax.scatter([r[name] for r in sel], y, s=8, color=COLOURS[o], label=f"{o} ({len(sel)})")
        ax.axhline(top * 0.97, color="grey", lw=0.6, ls=":")
        ax.set(xlabel=axis_label(name), ylabel="settle time (s)")
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    if not names:
        axes.flat[0].text(0.5, 0.5, "nothing varied", ha="center", va="center")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(f"{title}\n(runs that did not settle: above the dotted line)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def roa_heatmap(theta: np.ndarray, theta_dot: np.ndarray, rows: list[dict], title: str,
                path: Path) -> None:
    """Two heat maps over the (theta(0), theta_dot(0)) grid: the outcome, and the settle time."""
    shape = (len(theta), len(theta_dot))
    code = np.array([OUTCOMES.index(r["outcome"]) for r in rows], dtype=float).reshape(shape)
    st = np.array([np.nan if r["settle_time_s"] is None else r["settle_time_s"] for r in rows],
                  dtype=float).reshape(shape)

    def edges(v):
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = 0.5 * (v[1:] + v[:-1])
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    X, Y = edges(np.asarray(theta_dot, float)), edges(np.asarray(theta, float))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    cmap = ListedColormap([COLOURS[o] for o in OUTCOMES])
    a1.pcolormesh(X, Y, code, cmap=cmap, vmin=-0.5, vmax=len(OUTCOMES) - 0.5)
    for o in OUTCOMES:
        a1.scatter([], [], marker="s", color=COLOURS[o],
                   label=f"{o} ({int(np.sum(code == OUTCOMES.index(o)))})")
    a1.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=len(OUTCOMES))
    a1.set(xlabel="theta_dot(0) (rad/s)", ylabel="theta(0) (rad)", title="outcome")
    m = a2.pcolormesh(X, Y, np.ma.masked_invalid(st), cmap="viridis")
    fig.colorbar(m, ax=a2, label="settle time (s)")
    a2.set(xlabel="theta_dot(0) (rad/s)", ylabel="theta(0) (rad)",
           title="settle time (blank: not settled)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
