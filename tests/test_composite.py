"""The linearised argument of README 'The corrected controller' (derive/composite.py):
the composite law (60) is unstable for every positive gain, the single surface is stable
for the corrected gains on the paper vehicle."""
import numpy as np
import pytest
import sympy as sp

from derive import composite as comp
from derive import symbols as s
from wipcas.control.controllers import Gains
from wipcas.model.params import Params


def _numeric(coeffs, gains, params):
    lin = comp._linear_terms()
    vals = {getattr(s, n): v for n, v in params.as_dict().items() if n != "J_phi"}
    vals[s.J_phi] = params.J_phi
    vals.update({comp.c: gains.c, comp.k: gains.k1 + gains.k2, comp.k3: gains.k3, comp.c_v: gains.c_v})
    return np.array([float(sp.sympify(cf).subs(lin).subs(vals)) for cf in coeffs])


@pytest.mark.slow
def test_composite_law_has_a_right_half_plane_root_for_any_positive_gains():
    rng = np.random.default_rng(7)
    coeffs = comp.composite_printed()
    for _ in range(5):
        g = Gains(**{**Gains.paper().as_dict(), **{k: float(rng.uniform(0.1, 20)) for k in ("c", "k1", "k2", "k3")}})
        num = _numeric(coeffs, g, Params.paper())
        assert num[-1] < 0
        assert np.max(np.roots(num).real) > 0


@pytest.mark.slow
def test_single_surface_is_hurwitz_for_the_corrected_gains():
    num = _numeric(comp.single_surface(), Gains.corrected(), Params.paper())
    assert np.all(num > 0)
    assert num[1] * num[2] > num[3]          # Routh-Hurwitz for a monic cubic
    assert np.max(np.roots(num).real) < 0


@pytest.mark.slow
def test_single_surface_loses_stability_when_c_v_exceeds_the_pendulum_ratio():
    p = Params.paper()
    too_big = 1.2 * p.m_p * p.l / p.J_theta
    g = Gains(**{**Gains.corrected().as_dict(), "c_v": too_big})
    num = _numeric(comp.single_surface(), g, p)
    assert np.max(np.roots(num).real) > 0


# ------------------------------------------------------------------ issue 20, A2
def _paper_lin_values():
    p = Params.paper()
    vals = {getattr(s, n): v for n, v in p.as_dict().items()}
    lin = comp._linear_terms()
    return {k_: float(v.subs(vals)) for k_, v in lin.items()}


def test_printed_longitudinal_loop_with_adapting_fhat_is_hurwitz_for_the_issue_20_example():
    """With f-hat adapting (linearised), the printed (43)+(54)+(60) longitudinal loop is Hurwitz
    for c = 3.2, k1 + k2 = 12, k3 = 0.012, Gamma1 = 48, Gamma3 = 34, lambda3 = 0.69."""
    lin = _paper_lin_values()
    coeffs = comp.printed_longitudinal_adaptive()
    num = np.array([float(sp.sympify(cf).subs(lin).subs(comp.HURWITZ_EXAMPLE)) for cf in coeffs])
    roots = np.roots(num)
    assert len(roots) == 5
    assert np.max(roots.real) < 0, roots
    # and the same law with Section 6's gains is not (the paper's Remark 2 is not borne out)
    xi0 = 0.867
    sec6 = {comp.c: 2.0, comp.k: 6.0, comp.k3: 2.0, comp.Gamma1: 10 * xi0, comp.Gamma3: 10 * xi0,
            s.lambda3: 2.0}
    num6 = np.array([float(sp.sympify(cf).subs(lin).subs(sec6)) for cf in coeffs])
    assert np.max(np.roots(num6).real) > 0


def test_printed_longitudinal_constant_term_is_positive_for_all_positive_gains():
    coeffs = comp.printed_longitudinal_adaptive()
    const = coeffs[-1]
    expect = comp.Gamma3 * s.lambda3 * (comp.A1 * comp.G_V - comp.A2 * comp.G_T) / comp.G_V
    assert sp.simplify(const - expect) == 0
    lin = comp._linear_terms()
    assert sp.simplify((comp.A1 * comp.G_V - comp.A2 * comp.G_T).subs(lin)).is_positive


def test_printed_yaw_law_is_unstable_for_every_positive_gain():
    """(66)+(67) with the planner (21): the constant coefficient is -Gamma5 lambda1 v_d^2 < 0."""
    coeffs = comp.printed_yaw()
    const = sp.simplify(coeffs[-1].subs(comp.Gh_W, comp.G_W))
    assert sp.simplify(const + comp.Gamma5 * s.lambda1 * s.v_d ** 2) == 0     # symbolically
    rng = np.random.default_rng(20)
    syms = sorted({x for cf in coeffs for x in sp.sympify(cf).free_symbols}, key=str)
    for _ in range(50):                                                      # and at random gains
        vals = {x: float(rng.uniform(0.05, 30.0)) for x in syms}
        vals[comp.Gh_W] = vals[comp.G_W] * float(rng.uniform(0.2, 5.0))   # any g-hat of g's sign
        num = np.array([float(sp.sympify(cf).subs(vals)) for cf in coeffs])
        assert num[-1] < 0
        assert np.max(np.roots(num).real) > 0
