"""An animation of one run: top view (path, reference, the vehicle's footprint with its
heading) beside a side view (wheel and tilting body, to scale), issue 20 B12.

    build_animation(columns, vehicle, info) -> Animation   (fig, frames, update(i))
    write_animation(columns, vehicle, info, path)          -> number of frames written

``columns`` as ``SimResult.columns`` (t, x, y, phi, theta, v, x_d, y_d); ``vehicle`` the
geometry ``{"r": wheel radius, "l": axle to body centre of gravity, "d": track width}`` in
metres (numbers, so this layer needs no model).  The side view draws the wheel (radius r)
and the body as a rod from the axle to its centre of gravity (length l), tilted by theta
(theta > 0 leans forward, in the direction of positive v), in coordinates that follow the axle
(the axle is at x = 0); ground marks every 0.5 m scroll by the distance travelled, int v dt.

Frames: the run is sampled at :data:`FPS` frames per second of simulated time, but at most
:data:`MAX_FRAMES` frames (a longer run plays faster than real time; the title says how
much).  ``.gif`` is written with matplotlib's PillowWriter (Pillow is a matplotlib
dependency); ``.mp4`` with FFMpegWriter, only when ffmpeg is installed.  Figure size
:data:`FIGSIZE` inches at :data:`ANIM_DPI` dpi (800 x 400 pixels).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure

__all__ = ["FPS", "MAX_FRAMES", "FIGSIZE", "ANIM_DPI", "EXTENSIONS", "frame_indices",
           "Animation", "build_animation", "write_animation", "writer_for"]

#: Frames per second of simulated time (and of the video).
FPS = 15
#: Most frames of one animation (a longer run is subsampled more: at most 20 s of video).
MAX_FRAMES = 300
FIGSIZE = (10.0, 5.0)
ANIM_DPI = 80
#: The file types --animate writes.
EXTENSIONS = (".gif", ".mp4")


def frame_indices(t: np.ndarray) -> np.ndarray:
    """Indices into the output grid ``t`` of the frames: one every 1/FPS s of simulated time,
    at most MAX_FRAMES (evenly spread), always including the first and last sample."""
    t = np.asarray(t, dtype=float)
    ok = np.flatnonzero(np.isfinite(t))
    if ok.size == 0:
        raise ValueError("animation: the run has no finite times to animate")
    t0, t1 = t[ok[0]], t[ok[-1]]
    n = int(min(MAX_FRAMES, max(2, math.floor((t1 - t0) * FPS) + 1)))
    idx = np.searchsorted(t[ok], np.linspace(t0, t1, n))
    return np.unique(ok[np.clip(idx, 0, ok.size - 1)])


def speedup(t: np.ndarray, frames: np.ndarray) -> float:
    """How much faster than real time the animation plays at FPS."""
    span = float(t[frames[-1]] - t[frames[0]])
    return span / (max(len(frames) - 1, 1) / FPS) if span > 0 else 1.0


@dataclass
class Animation:
    """A built animation: the figure, the output-grid index of each frame, ``update(i)``
    drawing frame i (returns the changed artists) and the side view's body rod
    (``body.get_data()`` is ([x_axle, x_cg], [y_axle, y_cg]) in metres)."""

    fig: Figure
    frames: np.ndarray
    update: Callable[[int], list]
    body: object
    speedup: float


def _finite(a) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True).ravel()
    a[~np.isfinite(a)] = np.nan
    return a


def build_animation(columns: dict, vehicle: dict, info: dict) -> Animation:
    """The figure and per-frame update of a run (see the module docstring)."""
    c = {k: _finite(columns[k]) for k in ("t", "x", "y", "phi", "theta", "v", "x_d", "y_d")}
    r, l, d = (float(vehicle[k]) for k in ("r", "l", "d"))
    t = c["t"]
    frames = frame_indices(t)
    # distance travelled (trapezoid of v), for the side view
    v = np.nan_to_num(c["v"])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(np.nan_to_num(t)))])
    fast = speedup(t, frames)

    fig = Figure(figsize=FIGSIZE)
    top, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1.0]})
    top.plot(c["x_d"], c["y_d"], "k--", lw=1.0, label="reference")
    trail, = top.plot([], [], "b-", lw=1.4, label="path")
    ref_dot, = top.plot([], [], "ko", ms=4, label="reference now")
    foot, = top.plot([], [], "-", color="tab:orange", lw=2.0, label="vehicle")
    head, = top.plot([], [], "-", color="tab:red", lw=2.0)
    xs = np.concatenate([c["x"], c["x_d"]])
    ys = np.concatenate([c["y"], c["y_d"]])
    pad = max(d, r) * 1.5
    if np.isfinite(xs).any() and np.isfinite(ys).any():
        top.set_xlim(np.nanmin(xs) - pad, np.nanmax(xs) + pad)
        top.set_ylim(np.nanmin(ys) - pad, np.nanmax(ys) + pad)
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("top view")
    top.legend(loc="upper left", fontsize=7)

    side.axhline(0.0, color="0.3", lw=1.0)
    ticks, = side.plot([], [], "|", color="0.4", ms=8)     # ground marks every 0.5 m, scrolling
    theta_c = np.linspace(0.0, 2.0 * math.pi, 60)
    wheel, = side.plot(r * np.cos(theta_c), r + r * np.sin(theta_c), "k-", lw=1.5)
    spoke, = side.plot([], [], "k-", lw=1.0)
    body, = side.plot([], [], "-", color="tab:orange", lw=4.0, solid_capstyle="round")
    cg, = side.plot([], [], "o", color="tab:red", ms=6)
    span = 1.5 * (l + r)
    # fixed limits (the view follows the axle): the axes are drawn alike in every frame
    side.set_xlim(-span, span)
    side.set_ylim(-0.2 * (l + r), r + 1.7 * l)
    side.set_aspect("equal", adjustable="box")
    side.set_xlabel("position relative to the axle [m]")
    side.set_ylabel("height [m]")
    side.set_title("side view (to scale)")
    label = side.text(0.02, 0.96, "", transform=side.transAxes, va="top", fontsize=8)
    fig.suptitle(f"{info.get('scenario')} ({info.get('variant')} controller)"
                 + (f", played x{fast:.2g}" if fast > 1.001 else ""), fontsize=10)
    fig.tight_layout()

    def update(i: int) -> list:
        j = int(frames[i])
        x, y, phi, th = c["x"][j], c["y"][j], c["phi"][j], c["theta"][j]
        trail.set_data(c["x"][:j + 1], c["y"][:j + 1])
        ref_dot.set_data([c["x_d"][j]], [c["y_d"][j]])
        # footprint: the axle (track d) across the heading, and a heading arrow of length r
        nx, ny = -math.sin(phi), math.cos(phi)
        foot.set_data([x - nx * d / 2, x + nx * d / 2], [y - ny * d / 2, y + ny * d / 2])
        head.set_data([x, x + r * math.cos(phi)], [y, y + r * math.sin(phi)])
        sj = s[j]
        roll = -sj / r if r > 0 else 0.0       # the wheel turns with the distance travelled
        spoke.set_data([0.0, r * math.sin(roll)], [r, r + r * math.cos(roll)])
        tip = (l * math.sin(th), r + l * math.cos(th))
        body.set_data([0.0, tip[0]], [r, tip[1]])
        cg.set_data([tip[0]], [tip[1]])
        first = math.ceil((sj - span) / 0.5) * 0.5
        marks = np.arange(first, sj + span, 0.5) - sj
        ticks.set_data(marks, np.zeros_like(marks))
        label.set_text(f"t = {t[j]:.2f} s   theta = {th:+.3f} rad\n"
                       f"v = {c['v'][j]:+.2f} m/s   travelled {sj:+.2f} m")
        return [trail, ref_dot, foot, head, wheel, spoke, body, cg, ticks, label]

    return Animation(fig, frames, update, body, fast)


def writer_for(path: Path, what: str = "--animate"):
    """The matplotlib writer for ``path``'s extension; ValueError (one line, naming
    ``what``) for another extension or an mp4 without ffmpeg."""
    from matplotlib import animation as mpl_animation

    ext = Path(path).suffix.lower()
    if ext == ".gif":
        return mpl_animation.PillowWriter(fps=FPS)
    if ext == ".mp4":
        if not mpl_animation.FFMpegWriter.isAvailable():
            raise ValueError(f"{what} = {Path(path).name}: writing .mp4 needs ffmpeg, which is "
                             "not installed; use a .gif name instead (e.g. animation.gif)")
        return mpl_animation.FFMpegWriter(fps=FPS)
    raise ValueError(f"{what} = {Path(path).name}: must end in {' or '.join(EXTENSIONS)} "
                     "(e.g. animation.gif)")


def write_animation(columns: dict, vehicle: dict, info: dict, path) -> int:
    """Write the animation to ``path`` (.gif, or .mp4 with ffmpeg); returns the frame count.
    The caller provides atomicity (wipcas sim writes it into the staged run directory)."""
    path = Path(path)
    writer = writer_for(path)
    anim = build_animation(columns, vehicle, info)
    # the writer's own loop (one draw per frame; FuncAnimation.save draws each frame twice)
    with writer.saving(anim.fig, str(path), ANIM_DPI):
        for i in range(len(anim.frames)):
            anim.update(i)
            writer.grab_frame()
    return len(anim.frames)
