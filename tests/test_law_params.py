"""The parameterised law and reference: c and k are inputs, and substituting the numbers
gives the numeric conveniences (Controller.law, Trajectory.function) exactly."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wipcas.control.controllers import GAIN_NAMES, Controller, Gains, initial_adaptive, law
from wipcas.model.params import PARAM_NAMES, Params
from wipcas.control.trajectory import REF_NAMES, make_trajectory, trajectory_function

RNG = np.random.default_rng(8)


def _law_fn(structure, n_a):
    t, y, a, ref = ca.SX.sym("t"), ca.SX.sym("y", 7), ca.SX.sym("a", n_a), ca.SX.sym("ref", 7)
    c = ca.SX.sym("c", structure.n_c)
    tau, a_dot, diag = law(structure, t, y, a, ref, c)
    return ca.Function("law", [t, y, a, ref, c], [tau, a_dot, ca.vertcat(*diag.values())])


@pytest.mark.parametrize("variant", ["corrected", "printed"])
def test_symbolic_c_matches_numeric_law(variant):
    nominal = Params.paper().replace(m_p=3.6, l=0.9)
    ctrl = Controller.build(variant, nominal, Gains.defaults(variant))
    f = _law_fn(ctrl.structure, ctrl.n_adaptive)
    assert not f.has_free()
    assert ctrl.param_names() == [f"nominal.{k}" for k in PARAM_NAMES] + list(GAIN_NAMES)
    c = ctrl.param_vector()
    assert c.shape == (len(ctrl.param_names()),)
    np.testing.assert_array_equal(c[:10], nominal.as_vector())
    t, y, a, ref = ca.SX.sym("t"), ca.SX.sym("y", 7), ca.SX.sym("a", ctrl.n_adaptive), ca.SX.sym("ref", 7)
    tau, a_dot, diag = ctrl.law(t, y, a, ref)
    g = ca.Function("g", [t, y, a, ref], [tau, a_dot, ca.vertcat(*diag.values())])
    for _ in range(5):
        args = (RNG.uniform(0, 5), RNG.uniform(-0.3, 0.3, 7), ctrl.initial_adaptive()
                + 0.01 * RNG.standard_normal(ctrl.n_adaptive), RNG.uniform(-1, 1, 7))
        for u, v in zip(f(*args, c), g(*args)):
            np.testing.assert_allclose(np.array(u), np.array(v), rtol=1e-13, atol=1e-13)


def test_c_really_is_an_input():
    ctrl = Controller.build("corrected", Params.paper())
    f = _law_fn(ctrl.structure, ctrl.n_adaptive)
    args = (0.3, RNG.uniform(-0.3, 0.3, 7), ctrl.initial_adaptive(), RNG.uniform(-1, 1, 7))
    c = ctrl.param_vector()
    base = np.array(f(*args, c)[0])
    for i in range(len(c)):
        c2 = c.copy()
        c2[i] *= 1.3
        other = Controller(ctrl.variant, Gains(**dict(zip(GAIN_NAMES, c2[10:]))),
                           Params.from_vector(c2[:10]), ctrl.fuzzy)
        np.testing.assert_allclose(np.array(f(*args, c2)[0]), np.array(other.law(*args)[0]),
                                   rtol=1e-12, atol=1e-13)
    assert not np.allclose(np.array(f(*args, c * 1.3)[0]), base)


def test_initial_adaptive_symbolic():
    ctrl = Controller.build("corrected", Params.paper().replace(m_p=2.0))
    c = ca.SX.sym("c", ctrl.structure.n_c)
    f = ca.Function("a0", [c], [initial_adaptive(ctrl.structure, c)])
    np.testing.assert_allclose(np.array(f(ctrl.param_vector())).ravel(), ctrl.initial_adaptive(),
                               rtol=1e-15)
    other = Controller.build("corrected", Params.paper())
    assert not np.allclose(np.array(f(other.param_vector())).ravel(), ctrl.initial_adaptive())


def test_wrong_c_length_is_named():
    ctrl = Controller.build("corrected", Params.paper())
    with pytest.raises(ValueError, match="parameter vector c: expected 27"):
        law(ctrl.structure, 0.0, ca.DM.zeros(7), ca.DM.zeros(ctrl.n_adaptive), ca.DM.zeros(7),
            np.zeros(3))


@pytest.mark.parametrize("kind, keys", [("circle", {"radius": 2.0, "omega": -0.5}),
                                        ("line", {"speed": 0.7, "heading": 0.3}),
                                        ("figure8", {"size": 1.5, "omega": 0.4}),
                                        ("paper_printed", {"radius": 2.0, "omega": 0.5})])
def test_trajectory_function_keys_are_inputs(kind, keys):
    tr = make_trajectory(kind, **keys)
    F = trajectory_function(kind)
    assert F.size1_out(0) == len(REF_NAMES) and not F.has_free()
    k = tr.param_vector()
    assert list(k) == [keys[n] for n in tr.key_names()]
    for t in (0.0, 1.3, 7.9):
        np.testing.assert_allclose(np.array(F(t, k)).ravel(), np.array(tr.function()(t)).ravel(),
                                   rtol=1e-14, atol=1e-14)
    other = make_trajectory(kind, **{n: 1.5 * v if v else 0.2 for n, v in keys.items()})
    np.testing.assert_allclose(np.array(F(2.0, other.param_vector())).ravel(),
                               np.array(other.function()(2.0)).ravel(), rtol=1e-14, atol=1e-14)
