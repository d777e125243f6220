"""Figures 5-10 of Section 6 for one run, plus the wheel torques against their limit.

    plot_all(columns, info, figures)          -> {name: matplotlib Figure}
    write_figures(columns, info, out_dir, formats=("png",), figures) -> [paths]

``figures`` names the figures (ids of :data:`FIGURE_BUILDERS`, the controller family's
``figures``); None gives Section 6's figures as printed (:data:`PAPER_FIGURES`).

``columns`` as SimResult.columns (or read back from trajectory.csv); ``info`` the
metrics dict (scenario, variant, message, fell, t_fall, torque_limit_Nm).  The
figures are built as bare :class:`matplotlib.figure.Figure` objects: this module
never selects a backend (the CLI chooses Agg; a notebook keeps its own) and never
fails on NaN, inf or huge values (they are left out, and a panel without finite
data says so).  PNG is written at :data:`DPI` dpi.  Every axis carries a unit.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from wipcas.plots.formats import DPI, FORMATS  # noqa: F401  (re-exported)
#: File names of the paper's figures, in order (file = name + "." + format).
FIGURE_NAMES = ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig9_fv_gv",
                "fig10_fw_gw", "fig_torques")
FIGURES = tuple(f"{n}.png" for n in FIGURE_NAMES)
#: Values beyond this magnitude are not plotted (they only break the axis scaling).
PLOT_LIMIT = 1e12


def _clean(a) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True).ravel()
    a[~np.isfinite(a) | (np.abs(a) > PLOT_LIMIT)] = np.nan
    return a


def _has_data(*arrays) -> bool:
    return any(np.isfinite(a).any() for a in arrays)


def _no_data(ax) -> None:
    ax.text(0.5, 0.5, "no finite values to plot", ha="center", va="center",
            transform=ax.transAxes, color="0.4")


def _fig(info: dict, number: str, what: str) -> str:
    """``Fig. <number>: <what>`` for a run of the paper's vehicle (``info["paper_vehicle"]``),
    else ``<what>`` alone: another robot's run is not the paper's figure (issue 20, B6)."""
    return f"Fig. {number}: {what}" if info.get("paper_vehicle") is True else what


def _title(fig, info: dict, what: str) -> None:
    msg, outcome = info.get("message"), info.get("outcome")
    if outcome == "settled" and isinstance(info.get("settle_time_s"), (int, float)):
        msg = f"settled at t = {info['settle_time_s']:.2f} s"
    elif outcome and outcome != msg and not str(msg).startswith(str(outcome)):
        msg = f"{outcome}: {msg}"
    sub = f"{info.get('scenario')} ({info.get('variant')} controller): {msg}"
    fig.suptitle(f"{what}\n{' '.join(sub.split())}", fontsize=10)


def _mark_fall(ax, info: dict) -> None:
    tf = info.get("t_fall")
    if info.get("fell") and isinstance(tf, (int, float)) and np.isfinite(tf):
        ax.axvline(tf, color="red", lw=0.8, ls=":", label=f"fall, t = {tf:.2f} s")


def _finish(fig, axes) -> Figure:
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend() is None and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def _time_panels(c, info, what, panels, figsize=(7.5, 6)) -> Figure:
    """Stacked time plots; ``panels`` = [(ylabel with unit, [(column, label, style)])]."""
    fig = Figure(figsize=figsize)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    t = c["t"]
    for ax, (ylabel, series) in zip(axes, panels):
        ys = [(c[col], label, style) for col, label, style in series if col in c]
        if not ys or not _has_data(*(y for y, _, _ in ys)):
            _no_data(ax)
        for y, label, style in ys:
            ax.plot(t, y, style, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        _mark_fall(ax, info)
    axes[-1].set_xlabel("t [s]")
    _title(fig, info, what)
    return _finish(fig, axes)


def _fig_xy(c, info) -> Figure:
    fig = Figure(figsize=(6.5, 6))
    ax = fig.subplots()
    x, y = c["x"], c["y"]
    ax.plot(c["x_d"], c["y_d"], "k--", lw=1.2, label="desired (x_d, y_d)")
    ax.plot(x, y, "b-", lw=1.4, label="actual (x, y)")
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if ok.size:
        ax.plot(x[ok[0]], y[ok[0]], "go", ms=6, label="start")
        ax.plot(x[ok[-1]], y[ok[-1]], "rx" if info.get("fell") else "bs", ms=7,
                label="fell here" if info.get("fell") else "end")
        ax.set_aspect("equal", adjustable="datalim")
    if not _has_data(x, y, c["x_d"], c["y_d"]):
        _no_data(ax)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    _title(fig, info, _fig(info, "5", "actual and desired x-y path"))
    return _finish(fig, [ax])


def _zoom_inset(ax, t, series, info) -> None:
    """Inset of the last half (at most 10 s) when the tail is small compared with the run."""
    finite_t = t[np.isfinite(t)]
    if finite_t.size < 2 or info.get("fell"):
        return
    t_first, t_last = float(finite_t[0]), float(finite_t[-1])
    t0 = max(t_first + 0.5 * (t_last - t_first), t_last - 10.0)
    m = t >= t0
    tail = np.concatenate([y[m] for y, _ in series])
    full = np.concatenate([y for y, _ in series])
    if m.sum() < 2 or not np.isfinite(tail).all() or not np.isfinite(full).any():
        return
    tail_max, full_max = float(np.max(np.abs(tail))), float(np.nanmax(np.abs(full)))
    if not tail_max < 0.3 * max(full_max, 1e-12):
        return
    # the inset's top stays well inside the panel, so that its title sits below the panel's
    # frame; the title goes right, the y offset label ("1e-6") left (issue 20, B5)
    ins = ax.inset_axes([0.45, 0.42, 0.52, 0.38])
    for y, st in series:
        ins.plot(t[m], y[m], st, lw=1.0)
    span = max(tail_max, 1e-6) * 1.15
    ins.set_xlim(t0, t_last)
    ins.set_ylim(-span, span)
    ins.axhline(0.0, color="k", lw=0.5)
    ins.set_title(f"zoom, t >= {t0:.3g} s", fontsize=8, loc="right", pad=3)
    ins.tick_params(labelsize=7)
    ins.grid(True, alpha=0.3)
    ax.indicate_inset_zoom(ins, edgecolor="0.4")
    ax.legend(fontsize=8, loc="lower right")      # the inset takes the upper right


def _fig_errors(c, info) -> Figure:
    """Fig. 6 on two axes: x_e, y_e in m; phi_e in rad."""
    fig = _time_panels(c, info, _fig(info, "6", "posture tracking errors (19)"),
                       [("x_e, y_e [m]", [("x_e", "x_e", "b-"), ("y_e", "y_e", "g-")]),
                        ("phi_e [rad]", [("phi_e", "phi_e", "r-")])])
    top, bottom = fig.axes[0], fig.axes[1]
    _zoom_inset(top, c["t"], [(c["x_e"], "b-"), (c["y_e"], "g-")], info)
    _zoom_inset(bottom, c["t"], [(c["phi_e"], "r-")], info)
    return fig


def _fig_torques(c, info) -> Figure:
    fig = _time_panels(c, info, "Wheel torques tau_l, tau_r and their limit",
                       [("tau_l, tau_r [N m]", [("tau_l", "tau_l", "b-"), ("tau_r", "tau_r", "r-")])],
                       figsize=(7.5, 4))
    lim = info.get("torque_limit_Nm")
    ax = fig.axes[0]
    if isinstance(lim, (int, float)) and np.isfinite(lim) and lim < PLOT_LIMIT:
        for sign in (1, -1):
            ax.axhline(sign * lim, color="k", ls="--", lw=0.9,
                       label=f"limit +/-{lim:g} N m" if sign > 0 else None)
        ax.legend(fontsize=8, loc="best")
    else:
        ax.set_title("no torque limit", fontsize=8)
    return fig


def _fig_velocities(c, info) -> Figure:
    return _time_panels(
        c, info, _fig(info, "7", "velocity tracking"),
        [("v [m/s]", [("v_c", "v_c (planner)", "k--"), ("v", "v", "b-")]),
         ("omega [rad/s]", [("omega_c", "omega_c (planner)", "k--"), ("omega", "omega", "r-")])])


def _fig_tilt(c, info) -> Figure:
    return _time_panels(
        c, info, _fig(info, "8", "tilt angle and tilt rate"),
        [("theta [rad]", [("theta", "theta", "b-")]),
         ("theta_dot [rad/s]", [("theta_dot", "theta_dot", "r-")])])


def _fig_fs_gs(c, info) -> Figure:
    """Fig. 9 of a controller that estimates the composite f_s, g_s (corrected)."""
    return _time_panels(
        c, info, _fig(info, "9 (corrected variant)", "composite f_s = f_theta + c_v f_v and "
             "g_s = g_theta + c_v g_v\n(the corrected controller estimates these, not f_v and g_v)"),
        [("f_s [1/s^2]", [("f_s", "f_s (true)", "k--"), ("fhat_s", "fhat_s (estimate)", "b-")]),
         ("g_s [1/(N m s^2)]", [("g_s", "g_s (true)", "k--"),
                                ("ghat_s", "ghat_s (estimate)", "r-")])])


def _fig_fv_gv(c, info) -> Figure:
    return _time_panels(
        c, info, _fig(info, "9", "f_v, fhat_v and g_v, ghat_v"),
        [("f_v [m/s^2]", [("f_v", "f_v (true)", "k--"), ("fhat_v", "fhat_v (estimate)", "b-")]),
         ("g_v [m/(N m s^2)]", [("g_v", "g_v (true)", "k--"),
                                ("ghat_v", "ghat_v (estimate)", "r-")])])


def _fig_fw_gw(c, info) -> Figure:
    return _time_panels(
        c, info, _fig(info, "10", "f_omega, fhat_omega and g_omega, ghat_omega"),
        [("f_omega [rad/s^2]", [("f_omega", "f_omega (true)", "k--"),
                                ("fhat_omega", "fhat_omega (estimate)", "b-")]),
         ("g_omega [rad/(N m s^2)]", [("g_omega", "g_omega (true)", "k--"),
                                      ("ghat_omega", "ghat_omega (estimate)", "r-")])])


#: {figure id: (file name, builder(columns, info))}.  A controller family declares the ids
#: of its figures (``ControllerFamily.figures``); ``fig9_fs_gs`` is written as fig9_fv_gv
#: (Fig. 9 of the corrected controller, which estimates the composite f_s, g_s).
FIGURE_BUILDERS = {
    "fig5_xy": ("fig5_xy", _fig_xy),
    "fig6_errors": ("fig6_errors", _fig_errors),
    "fig7_velocities": ("fig7_velocities", _fig_velocities),
    "fig8_tilt": ("fig8_tilt", _fig_tilt),
    "fig9_fv_gv": ("fig9_fv_gv", _fig_fv_gv),
    "fig9_fs_gs": ("fig9_fv_gv", _fig_fs_gs),
    "fig10_fw_gw": ("fig10_fw_gw", _fig_fw_gw),
    "fig_torques": ("fig_torques", _fig_torques),
}
#: the figures when none are named: Section 6's Figs. 5-10 (as printed) and the torques
PAPER_FIGURES = ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig9_fv_gv",
                 "fig10_fw_gw", "fig_torques")


def plot_all(columns: dict, info: dict, figures=None) -> dict:
    """The figures of a run, {file name: Figure}.  ``figures``: ids of FIGURE_BUILDERS in
    order (the controller family's ``figures``; ``SimResult.figures()`` and ``wipcas sim``
    pass them); None: PAPER_FIGURES."""
    ids = PAPER_FIGURES if figures is None else tuple(figures)
    bad = [f for f in ids if f not in FIGURE_BUILDERS]
    if bad:
        raise ValueError(f"figures = {bad}: each must be one of {list(FIGURE_BUILDERS)}")
    c = {k: _clean(v) for k, v in columns.items()}
    out = {}
    for fid in ids:
        name, build = FIGURE_BUILDERS[fid]
        out[name] = build(c, info)
    return out


def write_figures(c: dict, info: dict, out_dir, formats=("png",), figures=None) -> list[Path]:
    """Write the figures (:func:`plot_all`'s ``figures``) into ``out_dir`` in each of
    ``formats`` (png at DPI dpi)."""
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"--format = {','.join(formats)}: each must be one of {list(FORMATS)}")
    out_dir = Path(out_dir)
    paths = []
    for name, fig in plot_all(c, info, figures).items():
        for fmt in formats:
            path = out_dir / f"{name}.{fmt}"
            fig.savefig(path, dpi=DPI, format=fmt)
            paths.append(path)
    return paths
