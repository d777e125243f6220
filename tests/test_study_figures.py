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
