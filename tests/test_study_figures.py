"""Issue 20, B6: Monte Carlo and ROA figures at the run figures' 200 dpi, with units on every
parameter axis."""
import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from wipcas.plots.figures import DPI
from wipcas.studies import figures as sf


def _rows(names, n=12):
    rng = np.random.default_rng(1)
    out = []
    for i in range(n):
        r = {k: float(rng.uniform(0.5, 1.5)) for k in names}
        r.update(outcome="settled" if i % 3 else "fell", settle_time_s=float(5 + i) if i % 3 else None)
        out.append(r)
    return out


def test_study_figures_are_written_at_200_dpi(tmp_path):
    assert DPI == 200
    rows = _rows(["m_p", "theta"])
    sf.settle_histogram(rows, "t", tmp_path / "h.png")
    h, w = mpimg.imread(tmp_path / "h.png").shape[:2]
    assert (w, h) == (round(6.5 * DPI), round(4 * DPI))
    sf.outcome_scatter(rows, ["m_p", "theta"], "t", tmp_path / "s.png")
    h, w = mpimg.imread(tmp_path / "s.png").shape[:2]
    assert (w, h) == (round(2 * 4.2 * DPI), round(3.4 * DPI))


def test_parameter_axes_carry_units(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(plt, "close", lambda fig: seen.append(fig))
    sf.outcome_scatter(_rows(["m_p", "J_c", "l", "theta_dot"]), ["m_p", "J_c", "l", "theta_dot"],
                       "t", tmp_path / "s.png")
    labels = [ax.get_xlabel() for ax in seen[0].axes if ax.get_xlabel()]
    assert labels == ["m_p (kg)", "J_c (kg m^2)", "l (m)", "initial theta_dot (rad/s)"]
    with pytest.raises(KeyError, match="no unit"):
        sf.axis_label("mystery")


def test_mc_draws_both_figures_as_drawn_one_after_the_other(tmp_path):
    """wipcas mc draws the histogram in a forked child beside the scatter: the files are
    byte for byte those of drawing both here."""
    from wipcas.cli.commands.mc import draw_figures
    rows, names = _rows(["m_p", "l", "J_c"], n=40), ["m_p", "l", "J_c"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    draw_figures(rows, names, "t", tmp_path / "a", fork=True)
    sf.settle_histogram(rows, "t", tmp_path / "b" / "settle_time_hist.png")
    sf.outcome_scatter(rows, names, "t", tmp_path / "b" / "outcome_vs_parameters.png")
    for name in ("settle_time_hist.png", "outcome_vs_parameters.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_mc_figures_when_the_child_fails(tmp_path, monkeypatch):
    """A child that fails to draw the histogram (here: it raises in the child only) leaves
    it to the parent: both figures are still written, equal to drawing them here."""
    import os
    from wipcas.cli.commands.mc import draw_figures
    parent, real = os.getpid(), sf.settle_histogram

    def flaky(rows, title, path):
        if os.getpid() != parent:
            path.write_bytes(b"half a png")
            raise RuntimeError("child fails")
        real(rows, title, path)
    monkeypatch.setattr(sf, "settle_histogram", flaky)
    rows = _rows(["m_p"], n=20)
    draw_figures(rows, ["m_p"], "t", tmp_path, fork=True)
    real(rows, "t", tmp_path / "ref.png")
    assert (tmp_path / "settle_time_hist.png").read_bytes() == (tmp_path / "ref.png").read_bytes()
    assert (tmp_path / "outcome_vs_parameters.png").is_file()


def test_mc_figures_when_the_child_hangs(tmp_path, monkeypatch):
    """A child that never finishes (a lock held across the fork, say) is killed after the
    timeout and its figure drawn here: the command never hangs on it."""
    import os
    import time
    from wipcas.cli.commands import mc
    parent, real = os.getpid(), sf.settle_histogram

    def stuck(rows, title, path):
        if os.getpid() != parent:
            time.sleep(3600)
        real(rows, title, path)
    monkeypatch.setattr(sf, "settle_histogram", stuck)
    monkeypatch.setattr(mc, "CHILD_FIGURE_TIMEOUT_S", 0.5)
    rows = _rows(["m_p"], n=20)
    t0 = time.monotonic()
    mc.draw_figures(rows, ["m_p"], "t", tmp_path, fork=True)
    assert time.monotonic() - t0 < 60
    real(rows, "t", tmp_path / "ref.png")
    assert (tmp_path / "settle_time_hist.png").read_bytes() == (tmp_path / "ref.png").read_bytes()
