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


def test_single_surface_loses_stability_when_c_v_exceeds_the_pendulum_ratio():
    p = Params.paper()
    too_big = 1.2 * p.m_p * p.l / p.J_theta
    g = Gains(**{**Gains.corrected().as_dict(), "c_v": too_big})
    num = _numeric(comp.single_surface(), g, p)
    assert np.max(np.roots(num).real) > 0
