"""Figures 5-10 of Section 6 for one run (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FIGURES = ("fig5_xy.png", "fig6_errors.png", "fig7_velocities.png", "fig8_tilt.png",
           "fig9_fv_gv.png", "fig10_fw_gw.png")


def _title(fig, info: dict, what: str) -> None:
    sub = f"{info['scenario']} ({info['variant']} controller): {info['message']}"
    fig.suptitle(f"{what}\n{sub}", fontsize=10)


def _mark_fall(ax, info: dict) -> None:
    if info.get("fell") and info.get("t_fall") is not None:
        ax.axvline(info["t_fall"], color="red", lw=0.8, ls=":",
                   label=f"fall, t = {info['t_fall']:.2f} s")


def _finish(fig, ax_list, info, path: Path) -> None:
    for ax in ax_list:
        ax.grid(True, alpha=0.3)
        if ax.get_legend() is None and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _time_pair(c, info, path, what, top, bottom):
    """Two stacked time plots; ``top``/``bottom`` = (ylabel, [(column, label, style)])."""
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    for ax, (ylabel, series) in zip(axes, (top, bottom)):
        for col, label, style in series:
            ax.plot(c["t"], c[col], style, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        _mark_fall(ax, info)
    axes[-1].set_xlabel("t [s]")
    _title(fig, info, what)
    _finish(fig, axes, info, path)


def write_figures(c: dict, info: dict, out_dir: Path) -> list[Path]:
    """Write the six figures; ``c`` = columns, ``info`` = metrics dict (scenario,
    variant, message, fell, t_fall)."""
    out_dir = Path(out_dir)
    t = c["t"]

    # Fig. 5: x-y path
    fig, ax = plt.subplots(figsize=(6.5, 6))
    ax.plot(c["x_d"], c["y_d"], "k--", lw=1.2, label="desired (x_d, y_d)")
    ax.plot(c["x"], c["y"], "b-", lw=1.4, label="actual (x, y)")
    ax.plot(c["x"][0], c["y"][0], "go", ms=6, label="start")
    ax.plot(c["x"][-1], c["y"][-1], "rx" if info.get("fell") else "bs", ms=7,
            label="fell here" if info.get("fell") else "end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    _title(fig, info, "Fig. 5: actual and desired x-y path")
    _finish(fig, [ax], info, out_dir / FIGURES[0])

    # Fig. 6: posture errors with a zoomed inset of the tail
    fig, ax = plt.subplots(figsize=(7.5, 5))
    styles = (("x_e", "x_e [m]", "b-"), ("y_e", "y_e [m]", "g-"), ("phi_e", "phi_e [rad]", "r-"))
    for col, label, st in styles:
        ax.plot(t, c[col], st, lw=1.2, label=label)
    _mark_fall(ax, info)
    ax.legend(fontsize=8, loc="lower right", ncol=3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("posture error")
    t_last = float(t[-1])
    t0 = max(float(t[0]) + 0.5 * (t_last - float(t[0])), t_last - 10.0)
    m = t >= t0
    tail = np.concatenate([c[k][m] for k, _, _ in styles])
    full = max(float(np.max(np.abs(np.concatenate([c[k] for k, _, _ in styles])))), 1e-12)
    # the zoom only makes sense if the tail is small (converging); not for a fall
    if m.sum() >= 2 and not info.get("fell") and float(np.max(np.abs(tail))) < 0.3 * full:
        ins = ax.inset_axes([0.45, 0.5, 0.52, 0.45])
        for col, _, st in styles:
            ins.plot(t[m], c[col][m], st, lw=1.0)
        span = max(float(np.max(np.abs(tail))), 1e-6) * 1.15
        ins.set_xlim(t0, t_last)
        ins.set_ylim(-span, span)
        ins.axhline(0.0, color="k", lw=0.5)
        ins.set_title(f"zoom, t >= {t0:.3g} s", fontsize=8)
        ins.tick_params(labelsize=7)
        ins.grid(True, alpha=0.3)
        ax.indicate_inset_zoom(ins, edgecolor="0.4")
    _title(fig, info, "Fig. 6: posture tracking errors")
    _finish(fig, [ax], info, out_dir / FIGURES[1])

    # Fig. 7: velocities
    _time_pair(c, info, out_dir / FIGURES[2], "Fig. 7: velocity tracking",
               ("v [m/s]", [("v_c", "v_c (planner)", "k--"), ("v", "v", "b-")]),
               ("omega [rad/s]", [("omega_c", "omega_c (planner)", "k--"),
                                  ("omega", "omega", "r-")]))
    # Fig. 8: tilt
    _time_pair(c, info, out_dir / FIGURES[3], "Fig. 8: tilt angle and tilt rate",
               ("theta [rad]", [("theta", "theta", "b-")]),
               ("theta_dot [rad/s]", [("theta_dot", "theta_dot", "r-")]))
    # Fig. 9: f_v, g_v (or the composite f_s, g_s of the corrected controller)
    if "fhat_s" in c:
        _time_pair(c, info, out_dir / FIGURES[4],
                   "Fig. 9 (corrected variant): composite f_s = f_theta + c_v f_v and "
                   "g_s = g_theta + c_v g_v\n(the corrected controller estimates these, "
                   "not f_v and g_v)",
                   ("f_s", [("f_s", "f_s (true)", "k--"), ("fhat_s", "fhat_s (estimate)", "b-")]),
                   ("g_s", [("g_s", "g_s (true)", "k--"), ("ghat_s", "ghat_s (estimate)", "r-")]))
    else:
        _time_pair(c, info, out_dir / FIGURES[4], "Fig. 9: f_v, fhat_v and g_v, ghat_v",
                   ("f_v", [("f_v", "f_v (true)", "k--"), ("fhat_v", "fhat_v (estimate)", "b-")]),
                   ("g_v", [("g_v", "g_v (true)", "k--"), ("ghat_v", "ghat_v (estimate)", "r-")]))
    # Fig. 10: f_omega, g_omega
    _time_pair(c, info, out_dir / FIGURES[5], "Fig. 10: f_omega, fhat_omega and g_omega, ghat_omega",
               ("f_omega", [("f_omega", "f_omega (true)", "k--"),
                            ("fhat_omega", "fhat_omega (estimate)", "b-")]),
               ("g_omega", [("g_omega", "g_omega (true)", "k--"),
                            ("ghat_omega", "ghat_omega (estimate)", "r-")]))
    return [out_dir / f for f in FIGURES]
