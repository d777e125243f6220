"""Closed loop on the Section 6 scenario (each variant simulated once per module)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wipcas.sim.run import simulate
from wipcas.sim.scenario import Initial, IntegratorKind, Scenario, SimOptions


@pytest.fixture(scope="module")
def corrected():
    return simulate(Scenario.paper("corrected"))


@pytest.fixture(scope="module")
def printed():
    return simulate(Scenario.paper("printed"))


def test_corrected_does_not_fall(corrected):
    assert not corrected.fell and not corrected.diverged
    assert corrected.message == "completed"
    assert corrected.t[-1] == pytest.approx(20.0)


def test_corrected_settles_by_15s(corrected):
    c, late = corrected.columns, corrected.t >= 15.0
    assert late.sum() > 100
    assert np.max(np.abs(c["x_e"][late])) < 0.02
    assert np.max(np.abs(c["y_e"][late])) < 0.02
    assert np.max(np.abs(c["phi_e"][late])) < 0.02
    assert np.max(np.abs(c["theta"][late])) < 0.02


def test_printed_falls_at_measured_time(printed):
    # Measured outcome of the controller exactly as printed: it falls at t ~ 1.13 s.
    assert printed.fell
    assert 0.5 < printed.t_fall < 2.5
    assert "fell at t = " in printed.message
    assert f"{printed.t_fall:.3f}" in printed.message
    assert printed.t[-1] < 2.5
    assert abs(printed.columns["theta"][-1]) >= np.pi / 2


def test_unstable_config_reports_fall():
    sc = Scenario.paper("corrected", initial=Initial(theta=1.4, theta_dot=3.0),
                        sim=SimOptions(t_end=3.0))
    r = simulate(sc)
    assert r.fell and r.t_fall is not None and 0.0 < r.t_fall < 3.0
    assert r.message.startswith(f"fell at t = {r.t_fall:.3f} s")


def test_rk_agrees_with_cvodes():
    short = dict(t_end=2.0, dt_out=0.01)
    a = simulate(Scenario.paper("corrected", sim=SimOptions(**short, rtol=1e-9, atol=1e-11,
                                                            integrator=IntegratorKind.CVODES)))
    b = simulate(Scenario.paper("corrected", sim=SimOptions(**short, integrator=IntegratorKind.RK,
                                                            rk_step=1e-3)))
    assert a.message == b.message == "completed"
    for k in ("x", "y", "phi", "theta", "v", "omega", "theta_dot", "tau_l", "tau_r"):
        assert np.max(np.abs(a.columns[k] - b.columns[k])) < 1e-6, k


def test_tiny_max_steps_gives_clear_message():
    r = simulate(Scenario.paper("corrected", sim=SimOptions(t_end=2.0, max_steps=3,
                                                            integrator=IntegratorKind.CVODES)))
    assert r.diverged and not r.fell
    assert r.message.startswith("integrator cvodes failed between t = ")
    assert r.wall_time_s < 10


def test_wall_budget_gives_clear_message():
    r = simulate(Scenario.paper("corrected", sim=SimOptions(t_end=20.0, max_wall_s=1e-6)))
    assert r.diverged
    assert "wall-clock budget sim.max_wall_s" in r.message
    assert r.t[-1] < 20.0


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_the_simulated_plant_is_the_true_actuation(actuation):
    """The closed loop integrates the generated plant of [vehicle] actuation (not always the
    wheel one), and its true g_s diagnostic comes from the same model."""
    import casadi as ca
    from wipcas.model import exported as model
    from wipcas.sim.closedloop import closed_loop, initial_state, pack, structure_of
    sc = Scenario.paper("corrected", actuation=actuation)
    cl = closed_loop(structure_of(sc))
    X0, P = initial_state(sc), pack(sc)
    xdot = np.array(cl.rhs(0.0, X0, P)).ravel()[:7]
    d = dict(zip(cl.diag_names, np.array(cl.diag(0.0, X0, P, np.zeros(7))).ravel()))
    tau = np.array([d["tau_l"], d["tau_r"]])
    p = sc.vehicle.as_vector()
    want = np.array(model.plant("derived", actuation)(X0[:7], tau, p)).ravel()
    other = np.array(model.plant("derived", "body" if actuation == "wheel" else "wheel")(X0[:7], tau, p)).ravel()
    assert np.allclose(xdot, want, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(xdot - other)) > 1e-3
    sub = model.subsystems("derived", actuation)(x=ca.DM(X0[:7]), p=p)
    assert d["g_theta"] == pytest.approx(float(sub["g_theta"]), rel=1e-12)


@pytest.mark.slow
def test_paper_vehicle_with_body_motors_settles_with_tuned_gains():
    """Issue 9 §2: the corrected controller settles the paper scenario with actuation = "body".
    scenarios/paper_body.toml carries the gains `wipcas tune` designs for it; the controller
    believes body motors too, and the run integrates the body-mode plant."""
    from wipcas.io.config import load_scenario
    from wipcas.model.exported import Actuation
    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_body.toml")
    assert sc.actuation is Actuation.BODY and sc.controller.actuation is Actuation.BODY
    res = simulate(sc)
    m = res.metrics
    assert m["outcome"] == "settled", m["message"]
    assert m["settle_time_s"] < 10.0
    # the same gains on the wheel-mode plant are a different closed loop (it may even fall)
    other = simulate(dataclasses.replace(sc, actuation=Actuation.WHEEL))
    n = min(len(other.t), len(res.t))
    assert np.max(np.abs(other.states[:n, 3] - res.states[:n, 3])) > 1e-2
