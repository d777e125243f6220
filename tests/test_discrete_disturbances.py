"""Issue 20, B10: simulate_discrete takes the scenario's sensor noise (the continuous loop's
seeded held samples) and push, instead of refusing them."""
import dataclasses

import numpy as np
import pytest

from wipcas.sim import discrete
from wipcas.sim.integration import noise_samples
from wipcas.sim.scenario import Noise, Push, Scenario

DT, T_END = 0.01, 0.6


def _scenario(**changes):
    return dataclasses.replace(Scenario.paper("corrected"), **changes)


def _manual(sc, dt=DT, t_end=T_END):
    """The loop written out: the controller sees x(t_k) + the noise sample held at t_k."""
    ctrl = discrete.firmware_controller(sc)
    F_c, F_p = discrete._step_functions(ctrl.structure, sc.actuation)
    F_r, c = sc.trajectory.function(), ctrl.param_vector()
    from wipcas.sim.closedloop import initial_state
    X0 = np.asarray(initial_state(sc), dtype=float)
    x, a = X0[:7].copy(), X0[7:].copy()
    n = int(round(t_end / dt))
    per = int(round(1 / (sc.noise.rate_hz * dt)))
    nz = noise_samples(sc, n // per + 1)
    xs = [x]
    for k in range(n):
        y = x if nz is None else x + nz[k // per]
        tau, a = F_c(y, np.asarray(F_r(k * dt)).ravel(), a, dt, c)
        a = np.asarray(a).ravel()
        x = np.asarray(F_p(x, np.asarray(tau).ravel(), p := sc.vehicle.as_vector(), dt)).ravel()
        if sc.push is not None and abs((k + 1) * dt - sc.push.t) < 1e-12:
            x = x.copy()
            x[6] += sc.push.theta_dot
        xs.append(x)
    return np.array(xs)


def test_noise_is_the_seeded_held_noise_of_the_continuous_loop():
    sc = _scenario(noise=Noise(theta=0.01, theta_dot=0.02, seed=3, rate_hz=50.0))
    r = discrete.simulate_discrete(sc, t_end=T_END, dt=DT)
    assert not r.fell
    np.testing.assert_allclose(r.x, _manual(sc), rtol=0, atol=1e-12)
    clean = discrete.simulate_discrete(_scenario(), t_end=T_END, dt=DT)
    assert np.max(np.abs(r.tau - clean.tau)) > 1e-3             # the noise reaches the law
    again = discrete.simulate_discrete(sc, t_end=T_END, dt=DT)
    np.testing.assert_array_equal(again.x, r.x)                # seeded
    other = discrete.simulate_discrete(_scenario(noise=dataclasses.replace(sc.noise, seed=4)),
                                       t_end=T_END, dt=DT)
    assert np.max(np.abs(other.x - r.x)) > 0


def test_push_kicks_theta_dot_at_its_time():
    sc = _scenario(push=Push(t=0.3, theta_dot=0.5))
    r = discrete.simulate_discrete(sc, t_end=T_END, dt=DT)
    clean = discrete.simulate_discrete(_scenario(), t_end=T_END, dt=DT)
    k = 30
    np.testing.assert_array_equal(r.x[:k], clean.x[:k])                       # nothing before
    assert r.x[k, 6] - clean.x[k, 6] == pytest.approx(0.5, abs=1e-12)         # the kick at t = 0.3
    np.testing.assert_allclose(r.x, _manual(sc), rtol=0, atol=1e-12)


def test_noise_and_push_off_the_sample_grid_are_refused():
    with pytest.raises(ValueError, match="noise.rate_hz"):
        discrete.simulate_discrete(_scenario(noise=Noise(theta=0.01, rate_hz=300.0)), t_end=0.1, dt=DT)
    with pytest.raises(ValueError, match="push.t"):
        discrete.simulate_discrete(_scenario(push=Push(t=0.3, theta_dot=0.1)), t_end=0.2, dt=DT)
