"""Section 6 claims (wipcas.analysis.claims): the verdicts on the actual paper runs, and each
criterion flips where it says it does."""
import numpy as np
import pytest

from wipcas.analysis import claims
from wipcas.sim.run import simulate
from wipcas.sim.metrics import compute_metrics
from wipcas.sim.scenario import Scenario


@pytest.fixture(scope="module")
def paper_runs():
    out = {}
    for variant in ("corrected", "printed"):
        sc = Scenario.paper(variant)
        res = simulate(sc)
        m = compute_metrics(res)
        out[variant] = (sc, res, m, {c.key: c for c in claims.evaluate(res.columns, m)})
    return out


@pytest.mark.slow
def test_printed_fall_refutes_the_convergence_claims(paper_runs):
    _, res, m, cl = paper_runs["printed"]
    assert m["fell"] and 1.1 < m["t_fall"] < 1.2
    for key in ("a", "c", "d", "fig5", "fig7"):
        assert cl[key].verdict == f"does not hold (fell at {m['t_fall']:.2f} s)", key
    # the velocity kink at 2.5 s and the long-run bound of (e) cannot be evaluated
    for key in ("b", "e"):
        assert cl[key].verdict == f"not applicable (fell at {m['t_fall']:.2f} s)", key
    assert cl["d_s"].verdict.startswith("not applicable (not estimated")


@pytest.mark.slow
def test_corrected_paper_run_verdicts(paper_runs):
    _, res, m, cl = paper_runs["corrected"]
    assert cl["a"].verdict == claims.HOLDS
    assert cl["c"].verdict == claims.HOLDS
    assert cl["fig5"].verdict == claims.HOLDS
    # (d) as the paper states it: f_v, g_v are not estimated by the single-surface design
    assert cl["d"].verdict.startswith("not applicable (not estimated")
    # (d_s): ghat_s keeps a steady bias of about 9 % -> outside the 5 % band
    assert cl["d_s"].verdict == claims.FAILS
    assert "ghat_s: max relative err" in cl["d_s"].measured and "OUT" in cl["d_s"].measured
    c, t = res.columns, res.t
    rel = np.abs(c["ghat_s"] - c["g_s"])[t >= 5] / np.abs(c["g_s"][t >= 5])
    assert 0.07 < rel.max() < 0.12
    # Fig. 7: the verdict is the stated criterion on the run's own signals
    late = t >= claims.F7_T
    mv = np.max(np.abs(c["v"] - c["v_c"])[late])
    mw = np.max(np.abs(c["omega"] - c["omega_c"])[late])
    assert (cl["fig7"].verdict == claims.HOLDS) == (mv < claims.F7_V and mw < claims.F7_W)
    assert mv < 2 * claims.F7_V and mw < claims.F7_W
    # issue 20, A4: 0.0154 m/s against 0.015, 9.72e-4 rad/s against 1e-3 (-3 %): both
    # within the reading accuracy of a band the paper does not state (margins +3.0 %, -2.8 %)
    assert mv == pytest.approx(0.0154, abs=5e-5) and mw == pytest.approx(9.7e-4, abs=5e-6)
    assert cl["fig7"].verdict == claims.NOT_DECIDABLE
    assert "+3.0% of the band" in cl["fig7"].measured and "-2.8% of the band" in cl["fig7"].measured


@pytest.mark.slow
def test_corrected_claims_list_every_deviation(paper_runs):
    sc = paper_runs["corrected"][0]
    text = "\n".join(claims.deviations(sc))
    for needle in ("c = 3", "single sliding surface", "c_v = 0.1", "normalised g-hat",
                   "feed-forwards", "phi_d = omega_d t + pi/2", "v_d = R omega_d",
                   "omega_d = 0.5"):
        assert needle in text, needle
    md = claims.to_markdown([("run", {**paper_runs["corrected"][2], "deviations":
                                      claims.deviations(sc)}, [])])
    assert "c = 3 (paper: 2)" in md


def _columns(t, **over):
    n = t.size
    base = {k: np.zeros(n) for k in ("x", "y", "x_e", "y_e", "phi_e", "theta", "theta_dot",
                                     "v", "v_c", "omega", "omega_c")}
    base["x_d"], base["y_d"] = 2 * np.cos(0.5 * t), 2 * np.sin(0.5 * t)
    base["x"], base["y"] = base["x_d"].copy(), base["y_d"].copy()
    base["t"] = t
    base.update(over)
    return base


def test_fig7_and_fig5_criteria_flip_at_their_thresholds():
    t = np.linspace(0, 20, 2001)
    inside = _columns(t, v=np.full(t.size, 0.89 * claims.F7_V))
    outside = _columns(t, v=np.full(t.size, 1.11 * claims.F7_V))
    verdict = lambda cols, key: {c.key: c for c in claims.evaluate(cols, {"fell": False})}[key].verdict
    assert verdict(inside, "fig7") == claims.HOLDS
    assert verdict(outside, "fig7") == claims.FAILS
    # within the reading accuracy (10 %) of either band: not decidable from the paper
    for scale in (0.95, 1.0, 1.05):
        near = _columns(t, v=np.full(t.size, scale * claims.F7_V))
        assert verdict(near, "fig7") == claims.NOT_DECIDABLE, scale
    w_near = _columns(t, omega=np.full(t.size, 0.97 * claims.F7_W))
    assert verdict(w_near, "fig7") == claims.NOT_DECIDABLE
    # one band clearly exceeded is a failure whatever the other
    both = _columns(t, v=np.full(t.size, 1.2 * claims.F7_V), omega=np.full(t.size, 0.97 * claims.F7_W))
    assert verdict(both, "fig7") == claims.FAILS
    far = _columns(t, x=2.05 * np.cos(0.5 * t), y=2.05 * np.sin(0.5 * t))
    assert verdict(_columns(t), "fig5") == claims.HOLDS
    assert verdict(far, "fig5") == claims.FAILS
    line = _columns(t, x_d=t, y_d=0 * t)
    assert verdict(line, "fig5") == claims.NA_NOT_CIRCLE


def test_d_bands_reject_an_estimate_that_only_follows_a_vanishing_signal():
    t = np.linspace(0, 20, 2001)
    f = np.exp(-t) + 0.01 * np.sin(3 * t)          # large early, small after 5 s
    g = np.full(t.size, -0.0746)
    cols = _columns(t, f_s=f, fhat_s=0 * t, g_s=g, ghat_s=0.91 * g,
                    f_omega=0 * t, fhat_omega=0 * t, g_omega=g, ghat_omega=g)
    d = {c.key: c for c in claims.evaluate(cols, {"fell": False})}["d_s"]
    assert d.verdict == claims.FAILS
    assert "fhat_s: max err" in d.measured and d.measured.count("OUT") == 2


@pytest.mark.slow
def test_claim_e_from_a_wrong_initial_ghat_omega():
    """scenarios/paper_ghat0.toml starts ghat_omega at half the nominal g_omega: (e) is then
    evaluated from a wrong estimate, not trivially."""
    from pathlib import Path
    from wipcas.io.config import load_scenario
    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_ghat0.toml")
    assert sc.controller.gains.ghat_omega0_scale == 0.5
    n = sc.controller.fuzzy.n_rules
    a0 = sc.controller.initial_adaptive()
    g_w = sc.controller.nominal_gains_upright()["g_omega"]
    assert np.allclose(a0[3 * n:], 0.5 * g_w)               # Theta_g_omega block
    assert np.allclose(Scenario.paper("corrected").controller.initial_adaptive()[3 * n:], g_w)
    res = simulate(sc)
    e = {c.key: c for c in claims.evaluate(res.columns, compute_metrics(res))}["e"]
    assert "a wrong initial estimate" in e.measured and "trivially" not in e.verdict
    assert e.verdict == claims.HOLDS
