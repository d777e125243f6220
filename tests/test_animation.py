"""``wipcas sim --animate`` (issue 20, B12): a valid gif with the expected frames and size, the
side view's body at theta, bad names as one-line errors, off by default (make sim)."""
from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wipcas.plots import animation as anim

ROOT = Path(__file__).resolve().parent.parent
VEH = {"r": 0.5, "l": 1.0, "d": 1.0}
INFO = {"scenario": "s", "variant": "corrected"}


def _columns(t_end=0.4, n=41):
    t = np.linspace(0.0, t_end, n)
    return dict(t=t, x=0.5 * t, y=0.1 * t ** 2, phi=0.2 * t, theta=0.3 * np.sin(5 * t),
                v=0.5 + 0 * t, x_d=0.5 * t, y_d=0 * t)


def test_frame_indices_rate_and_bound():
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    f = anim.frame_indices(t)
    assert len(f) == 10 * anim.FPS + 1 and f[0] == 0 and f[-1] == t.size - 1
    long = np.arange(0.0, 100.0, 0.01)
    f = anim.frame_indices(long)
    assert len(f) == anim.MAX_FRAMES
    assert anim.speedup(long, f) == pytest.approx(100.0 / ((anim.MAX_FRAMES - 1) / anim.FPS), rel=1e-3)


@pytest.mark.slow          # about 1 s per frame on a shared machine (matplotlib draws each)
def test_gif_is_valid_with_expected_frames_and_size(tmp_path):
    c = _columns()
    path = tmp_path / "a.gif"
    n = anim.write_animation(c, VEH, INFO, path)
    assert n == len(anim.frame_indices(c["t"])) == 7
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == n
        assert im.size == (int(anim.FIGSIZE[0] * anim.ANIM_DPI), int(anim.FIGSIZE[1] * anim.ANIM_DPI))


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                    reason="mp4 needs ffmpeg (optional; .gif needs nothing)")
def test_mp4_is_valid_h264_with_expected_frames_and_size(tmp_path):
    c = _columns()
    path = tmp_path / "a.mp4"
    n = anim.write_animation(c, VEH, INFO, path)
    out = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_frames",
                          "-show_entries", "stream=codec_name,width,height,nb_read_frames",
                          "-of", "default=noprint_wrappers=1", str(path)],
                         capture_output=True, text=True, check=True, timeout=60).stdout
    info = dict(line.split("=", 1) for line in out.split())
    assert info["codec_name"] == "h264" and int(info["nb_read_frames"]) == n == 7
    assert (int(info["width"]), int(info["height"])) == (
        int(anim.FIGSIZE[0] * anim.ANIM_DPI), int(anim.FIGSIZE[1] * anim.ANIM_DPI))


def test_side_view_body_angle_is_theta():
    c = _columns(t_end=2.0, n=201)
    a = anim.build_animation(c, VEH, INFO)
    for i in (3, 17):
        a.update(i)
        (x0, x1), (y0, y1) = a.body.get_data()
        j = a.frames[i]
        assert math.atan2(x1 - x0, y1 - y0) == pytest.approx(c["theta"][j], abs=1e-12)
        assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(VEH["l"])   # to scale
        assert y0 == pytest.approx(VEH["r"])                             # axle at wheel height


@pytest.mark.parametrize("name, match", [
    ("run.png", r"^--animate = 'run.png'.*must end in .gif or .mp4|--animate = run.png: must end"),
    ("sub/a.gif", r"^--animate = 'sub/a.gif': must be a file name inside the run directory"),
])
def test_bad_name_is_one_line_usage_error(name, match):
    from wipcas.base.errors import UsageError
    from wipcas.cli.commands.sim import check_animation
    with pytest.raises(UsageError, match=match) as err:
        check_animation(name)
    assert "\n" not in str(err.value)


def test_mp4_without_ffmpeg_names_option_and_suggests_gif(monkeypatch):
    from matplotlib import animation as mpl_animation
    monkeypatch.setattr(mpl_animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    with pytest.raises(ValueError, match=r"^--animate = a\.mp4: .*ffmpeg.*\.gif"):
        anim.writer_for(Path("a.mp4"))


def test_cli_bad_extension_exits_2_before_the_run(tmp_path):
    from wipcas.cli.app import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["sim", "--config", "scenarios/line_rk.toml", "--out", str(tmp_path / "r"),
                   "--animate", "x.avi"])
    assert rc == 2 and "--animate" in err.getvalue() and not (tmp_path / "r").exists()
    assert len(err.getvalue().strip().splitlines()) == 1


def test_make_sim_does_not_animate():
    text = (ROOT / "Makefile").read_text()
    sim = re.search(r"^sim:.*?(?=^\S)", text, re.S | re.M).group(0)
    assert "wipcas sim" in sim and "--animate" not in sim
    from wipcas.cli.app import build_parser
    assert build_parser().parse_args(["sim", "--config", "c", "--out", "o"]).animate is None


@pytest.mark.slow
def test_cli_animate_writes_into_run_dir_and_manifest(tmp_path):
    import json
    from wipcas.cli.app import main
    from wipcas.io.config import load_scenario, scenario_to_toml
    sc = load_scenario(ROOT / "scenarios" / "line_rk.toml")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.5))
    cfg = tmp_path / "short.toml"
    cfg.write_text(scenario_to_toml(sc))
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["sim", "--config", str(cfg), "--out", str(tmp_path / "r"), "--format", "none",
                   "--animate"])
    assert rc == 0
    gif = tmp_path / "r" / "animation.gif"
    with Image.open(gif) as im:
        assert im.n_frames == int(0.5 * anim.FPS) + 1
    manifest = json.loads((tmp_path / "r" / "manifest.json").read_text())
    assert "animation.gif" in json.dumps(manifest)
