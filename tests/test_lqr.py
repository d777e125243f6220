"""The LQR baseline (wipcas.control.lqr, variant "lqr")."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from wipcas.control import lqr
from wipcas.model import exported as model
from wipcas.sim.run import simulate
from wipcas.io.config import ConfigError, scenario_from_dict
from wipcas.control.controllers import Controller, law
from wipcas.model.params import Params
from wipcas.sim.scenario import Scenario

P = Params.paper()
G = lqr.LqrGains.defaults()


def test_linearisation_matches_finite_differences_of_the_plant():
    A, B = lqr.linearisation(P.as_vector(), "wheel")
    f = model.plant()
    h = 1e-6
    idx = list(lqr.Z_INDEX)
    for j, k in enumerate(idx):
        dx = np.zeros(7)
        dx[k] = h
        col = (np.array(f(dx, np.zeros(2), P.as_vector())) - np.array(f(-dx, np.zeros(2), P.as_vector()))) / (2 * h)
        assert np.allclose(col.ravel()[idx], A[:, j], atol=1e-6)
    for j in range(2):
        du = np.zeros(2)
        du[j] = h
        col = (np.array(f(np.zeros(7), du, P.as_vector())) - np.array(f(np.zeros(7), -du, P.as_vector()))) / (2 * h)
        assert np.allclose(col.ravel()[idx], B[:, j], atol=1e-6)


@pytest.mark.slow
def test_design_is_stabilising_and_feedforward_is_a_steady_acceleration():
    A, B = lqr.linearisation(P.as_vector(), "wheel")
    K, N = lqr.design(P.as_vector(), "wheel", G)
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0)
    assert np.all(np.linalg.eigvals(A).real.max() > 0)      # the open loop is unstable
    for acc in ([1.0, 0.0], [0.0, 1.0], [0.3, -0.7]):
        th, ul, ur = N @ np.array(acc)
        zdot = A @ np.array([0.0, th, 0.0, 0.0]) + B @ np.array([ul, ur])
        assert np.allclose(zdot, [acc[0], 0.0, 0.0, acc[1]], atol=1e-12)


def test_gain_matrix_is_a_runtime_parameter_not_baked_into_the_graph():
    c1 = Controller.build("lqr", P)
    c2 = Controller.build("lqr", P.replace(m_p=3.6))
    c3 = Controller.build("lqr", P, dataclasses.replace(G, q_theta=100.0))
    assert c1.structure == c2.structure == c3.structure
    names = c1.param_names()
    assert len(names) == c1.structure.n_c == len(c1.param_vector())
    assert "K[0,1]" in names and "N[2,1]" in names
    t = ca.SX.sym("t")
    y = ca.SX.sym("y", 7)
    ref = ca.SX.sym("ref", 7)
    c = ca.SX.sym("c", c1.structure.n_c)
    tau, a_dot, _ = law(c1.structure, t, y, ca.SX.zeros(0, 1), ref, c)
    assert a_dot.numel() == 0 and c1.n_adaptive == 0
    F = ca.Function("f", [t, y, ref, c], [tau])
    y0 = [0.1, 0.0, 0.2, 0.05, 0.3, 0.1, 0.0]
    r0 = [0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0]
    taus = [np.array(F(0.0, y0, r0, ctrl.param_vector())).ravel() for ctrl in (c1, c2, c3)]
    assert not np.allclose(taus[0], taus[1]) and not np.allclose(taus[0], taus[2])
    assert np.allclose(taus[0], np.array(c1.law(0.0, ca.DM(y0), ca.DM.zeros(0, 1), ca.DM(r0))[0]).ravel())


def test_lqr_settles_the_paper_scenario():
    sc = Scenario.paper("lqr")
    assert sc.controller.gains == lqr.LqrGains.defaults() and sc.trajectory.kind.value == "circle"
    m = simulate(sc).metrics
    assert m["outcome"] == "settled", m["message"]
    assert m["settle_time_s"] < 15.0


def test_lqr_config_keys_are_checked_against_the_variant():
    base = {"vehicle": {"preset": "paper"},
            "trajectory": {"kind": "line", "speed": 1.0, "heading": 0.0}}
    sc = scenario_from_dict({**base, "controller": {"variant": "lqr", "q_theta": 50.0}})
    assert sc.controller.gains.q_theta == 50.0
    with pytest.raises(ConfigError, match=r"\[controller\]\.k1"):
        scenario_from_dict({**base, "controller": {"variant": "lqr", "k1": 3.0}})
    with pytest.raises(ConfigError, match=r"\[controller\]\.q_v"):
        scenario_from_dict({**base, "controller": {"variant": "corrected", "q_v": 3.0}})
    # K is designed from the nominal model: the weights carry over to another vehicle
    other = {**base, "vehicle": {"preset": "paper", "m_p": 5.0, "actuation": "wheel"}}
    assert scenario_from_dict({**other, "controller": {"variant": "lqr"}}).vehicle.m_p == 5.0
    with pytest.raises(ConfigError, match="wipcas tune"):
        scenario_from_dict({**other, "controller": {"variant": "corrected"}})
    with pytest.raises(ConfigError, match=r"\[controller\]\.r = -1"):
        scenario_from_dict({**base, "controller": {"variant": "lqr", "r": -1.0}})
