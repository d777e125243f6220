"""Energy balance of the exported plant (generated/wip_plant*.casadi, wip_energy, wip_wheel_rates).

Unforced (tau = 0): E = T + U is conserved along trajectories of the derived plant
(integrated with CVODES, tight tolerances); the printed plant, whose V_m violates
Property 2, creates/destroys energy.
Forced: dE/dt = grad(E) . xdot equals the power of the motor torques:
tau_l theta_l' + tau_r theta_r' for the derived plant with the paper's actuation
(wheel), and tau_l (theta_l' - theta') + tau_r (theta_r' - theta') for body-mounted
motors (wip_plant_body), pointwise and integrated along trajectories.  It fails for
the printed plant (the printed B-bar doubles the yaw input gain, and its V_m is not
passive) and for each actuation's plant against the other's power.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from wipcas.model import exported as model
from wipcas.model.params import Params

T_END = 10.0
N_GRID = 201
PAPER = Params.paper().as_vector()
CONSERVE_TOL = 1e-7


@lru_cache(maxsize=None)
def _integrator(variant):
    X, P = ca.MX.sym("x", 7), ca.MX.sym("p", 10)
    ode = model.plant(variant)(X, ca.DM.zeros(2), P)
    grid = np.linspace(0.0, T_END, N_GRID)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 500000}
    return ca.integrator(f"unforced_{variant}", "cvodes", {"x": X, "p": P, "ode": ode},
                         0.0, grid[1:], opts)


def _trajectory(variant, x0, p):
    xf = np.array(_integrator(variant)(x0=x0, p=p)["xf"])
    xs = np.hstack([np.asarray(x0, float)[:, None], xf])
    en = model.energy()
    TU = np.array([np.array(en(xs[:, k], p), dtype=float).ravel() for k in range(xs.shape[1])])
    return xs, TU


def _drift(variant, x0, p):
    """max_t |E(t) - E(0)| / max(|E0|, T0, |U0|, 1e-3) and the trajectory."""
    xs, TU = _trajectory(variant, x0, p)
    E = TU.sum(axis=1)
    scale = max(abs(E[0]), TU[0, 0], abs(TU[0, 1]), 1e-3)
    return float(np.max(np.abs(E - E[0])) / scale), xs, TU


def _random_state(rng):
    return np.r_[rng.uniform(-1, 1, 3), rng.uniform(-1, 1), rng.uniform(-1, 1, 3)]


def _cases():
    rng = np.random.default_rng(20150817)
    cases = []
    for k in range(4):
        cases.append(pytest.param(_random_state(rng), PAPER, id=f"paper-{k}"))
    for k in range(4):
        cases.append(pytest.param(_random_state(rng), 10.0 ** rng.uniform(-1, 1, 10), id=f"random-{k}"))
    return cases


@pytest.mark.parametrize("x0, p", _cases())
def test_unforced_energy_conserved_derived(x0, p):
    drift, xs, TU = _drift("derived", x0, p)
    print(f"derived drift {drift:.2e}, theta in [{xs[3].min():.2f}, {xs[3].max():.2f}], "
          f"T in [{TU[:, 0].min():.3g}, {TU[:, 0].max():.3g}]")
    assert np.all(np.isfinite(xs))
    # something actually happened: energy moved between T and U (the pendulum falls)
    assert np.ptp(TU[:, 0]) > 1e-3 * max(1.0, TU[0, 0])
    assert drift <= CONSERVE_TOL


def test_unforced_energy_conserved_through_horizontal():
    """Pendulum falls through theta = +-pi/2 and beyond: no singularity in the model."""
    x0 = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.8, 0.0])
    drift, xs, _ = _drift("derived", x0, PAPER)
    assert np.max(np.abs(xs[3])) > np.pi  # swung past the downward position
    assert drift <= CONSERVE_TOL


def test_unforced_energy_drift_printed_is_large():
    """Printed V_m: (dM/dt/2 - V_m) is not skew, so dE/dt = 4 m_p l^2 sin(theta) cos(theta)
    theta' omega^2 != 0 whenever omega != 0 and theta' != 0."""
    rng = np.random.default_rng(7)
    drifts, derived = [], []
    for _ in range(4):
        x0 = _random_state(rng)
        x0[5] = rng.choice([-1, 1]) * rng.uniform(0.3, 1.0)  # omega != 0
        x0[6] = rng.choice([-1, 1]) * rng.uniform(0.3, 1.0)  # theta' != 0
        drifts.append(_drift("printed", x0, PAPER)[0])
        derived.append(_drift("derived", x0, PAPER)[0])
    print("relative energy drift over 10 s, printed plant:", ", ".join(f"{d:.3e}" for d in drifts))
    print("relative energy drift over 10 s, derived plant:", ", ".join(f"{d:.3e}" for d in derived))
    assert max(drifts) > 1e-3
    assert min(drifts) > 1e3 * max(derived)


def test_printed_instantaneous_power_imbalance():
    """tau = 0: dE/dt of the printed plant is exactly 4 m_p l^2 sin cos theta' omega^2."""
    rng = np.random.default_rng(8)
    dE = _power_function("printed")
    for _ in range(30):
        p = 10.0 ** rng.uniform(-1, 1, 10)
        x = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-2, 2, 3)]
        got, _, scale = (float(v) for v in dE(x, np.zeros(2), p))
        m_p, l, th, w, thd = p[0], p[7], x[3], x[5], x[6]
        want = 4 * m_p * l**2 * np.sin(th) * np.cos(th) * thd * w**2
        assert got == pytest.approx(want, abs=1e-10 * scale)


# ------------------------------------------------------------------ forced power balance
def _motor_power(actuation, X, U, P):
    """sum_i tau_i * (rate of the angle motor i turns): the wheel's own, or relative to the body."""
    rates = model.wheel_rates()(X, P)
    rel = rates - X[6] if actuation == "body" else rates
    return U[0] * rel[0] + U[1] * rel[1], ca.fabs(U[0] * rel[0]) + ca.fabs(U[1] * rel[1])


@lru_cache(maxsize=None)
def _power_function(variant, actuation="wheel", power_of=None):
    """(dE/dt, motor power, scale) with dE/dt = dE/dx . f(x, u, p) for the plant of
    (variant, actuation); the power is that of ``power_of`` (default: the same actuation)."""
    X, U, P = ca.MX.sym("x", 7), ca.MX.sym("u", 2), ca.MX.sym("p", 10)
    T, Upot = model.energy()(X, P)
    E = T + Upot
    xdot = model.plant(variant, actuation)(X, U, P)
    grad = ca.jacobian(E, X)
    terms = grad.T * xdot
    power, pscale = _motor_power(power_of or actuation, X, U, P)
    scale = ca.sum1(ca.fabs(terms)) + pscale
    return ca.Function(f"power_{variant}_{actuation}", [X, U, P], [ca.sum1(terms), power, scale])


def _wheel_yaw_inertia(p):
    """(m_w + J_w/r^2) d^2 / 2, the wheels' share of J_phi."""
    return 0.5 * (p[2] + p[3] / p[6] ** 2) * p[8] ** 2


def _forced_samples(n=200, seed=4, consistent=True):
    """Seeded (x, u, p); p spans four decades.  ``consistent``: J_phi = J_v + wheel share
    with J_v > 0 (a physical vehicle); otherwise J_phi is drawn independently."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        if k % 4 == 0:
            p = PAPER.copy()
        else:
            p = 10.0 ** rng.uniform(-2, 2, 10)
            if consistent:
                p[4] = 10.0 ** rng.uniform(-2, 2) + _wheel_yaw_inertia(p)
        x = np.r_[rng.uniform(-5, 5, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3, 3)]
        u = rng.uniform(-10, 10, 2)
        yield x, u, p


def test_forced_power_balance_derived():
    f = _power_function("derived")
    worst = 0.0
    for x, u, p in _forced_samples():
        dE, power, scale = (float(v) for v in f(x, u, p))
        worst = max(worst, abs(dE - power) / scale)
    print(f"derived: max |dE/dt - (tau_l theta_l' + tau_r theta_r')| / scale = {worst:.2e}")
    assert worst <= 1e-10


def test_forced_power_balance_derived_arbitrary_positive_parameters():
    """With J_phi drawn independently of the wheels (J_v = J_phi - wheel share may be very
    negative), wip_energy forms J_v and then adds the wheel share back, so dT/domega loses
    about log10(wheel share / J_phi) digits.  The balance holds to that conditioning."""
    f = _power_function("derived")
    worst, worst_raw = 0.0, 0.0
    for x, u, p in _forced_samples(400, seed=10, consistent=False):
        dE, power, scale = (float(v) for v in f(x, u, p))
        rel = abs(dE - power) / scale
        worst_raw = max(worst_raw, rel)
        worst = max(worst, rel / (1.0 + _wheel_yaw_inertia(p) / p[4]))
    print(f"derived, arbitrary p: max relative imbalance {worst_raw:.2e}, "
          f"divided by (1 + wheel share/J_phi) {worst:.2e}")
    assert worst <= 1e-13


def test_wheel_rates_rolling():
    rng = np.random.default_rng(5)
    f = model.wheel_rates()
    for _ in range(20):
        p = 10.0 ** rng.uniform(-1, 1, 10)
        x = rng.uniform(-2, 2, 7)
        r, d, v, w = p[6], p[8], x[4], x[5]
        np.testing.assert_allclose(np.array(f(x, p)).ravel(),
                                   [v / r - w * d / (2 * r), v / r + w * d / (2 * r)], rtol=1e-14)


def test_forced_power_balance_fails_printed():
    """Pure yaw torque on the printed plant at theta' = 0 (so the V_m defect is silent):
    dE/dt is twice the wheel power, from the doubled yaw row of the printed B-bar."""
    f = _power_function("printed")
    rng = np.random.default_rng(6)
    ratios, rel = [], []
    for _ in range(20):
        p = 10.0 ** rng.uniform(-1, 1, 10)
        x = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-1, 1), 0.0, rng.uniform(0.5, 2), 0.0]
        tau = rng.uniform(1, 5)
        u = np.array([-tau, tau])  # tau_v = 0, tau_omega = 2 tau
        dE, power, scale = (float(v) for v in f(x, u, p))
        ratios.append(dE / power)
        rel.append(abs(dE - power) / scale)
    np.testing.assert_allclose(ratios, 2.0, rtol=1e-10)
    # and at generic states and inputs the balance is far off
    generic = [abs(a - b) / c for a, b, c in
               ((float(v) for v in f(x, u, p)) for x, u, p in _forced_samples(50, seed=9))]
    print(f"printed: min relative power imbalance (pure yaw) {min(rel):.2e}, "
          f"median at generic states {np.median(generic):.2e}")
    assert min(rel) > 0.1
    assert np.median(generic) > 1e-2


# ------------------------------------------------------------------ both actuations
@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_forced_power_balance_each_actuation(actuation):
    """Pointwise: dE/dt of wip_plant / wip_plant_body is its own motors' power."""
    f = _power_function("derived", actuation)
    worst = 0.0
    for x, u, p in _forced_samples(200, seed=12):
        dE, power, scale = (float(v) for v in f(x, u, p))
        worst = max(worst, abs(dE - power) / scale)
    print(f"{actuation}: max |dE/dt - motor power| / scale = {worst:.2e}")
    assert worst <= 1e-10


@pytest.mark.parametrize("plant_act, power_act", [("wheel", "body"), ("body", "wheel")])
def test_power_balance_distinguishes_the_actuations(plant_act, power_act):
    """Each plant violates the other actuation's power by exactly (tau_l + tau_r) theta'
    (the work of the chassis reaction), so the balance test can tell them apart."""
    f = _power_function("derived", plant_act, power_of=power_act)
    rng = np.random.default_rng(13)
    for x, u, p in _forced_samples(40, seed=13):
        x = x.copy()
        x[6] = rng.uniform(0.5, 3.0) * rng.choice([-1, 1])
        dE, power, scale = (float(v) for v in f(x, u, p))
        sign = 1.0 if plant_act == "wheel" else -1.0   # wheel plant: dE/dt - body power = +tau_v theta'
        assert dE - power == pytest.approx(sign * (u[0] + u[1]) * x[6], abs=1e-9 * scale)


@lru_cache(maxsize=None)
def _work_integrator(actuation, t_end, n):
    """Integrate [x; W] with W' = motor power, constant torques u (a parameter)."""
    X, U, P, W = ca.MX.sym("x", 7), ca.MX.sym("u", 2), ca.MX.sym("p", 10), ca.MX.sym("W")
    ode = ca.vertcat(model.plant("derived", actuation)(X, U, P), _motor_power(actuation, X, U, P)[0])
    grid = np.linspace(0.0, t_end, n)
    opts = {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 200000}
    return ca.integrator(f"work_{actuation}", "cvodes",
                         {"x": ca.vertcat(X, W), "p": ca.vertcat(U, P), "ode": ode},
                         0.0, grid[1:], opts)


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_energy_change_equals_motor_work_along_trajectories(actuation):
    """E(t) - E(0) = integral of the motor power along integrated trajectories with
    constant torques, while the state moves far (the pendulum swings)."""
    rng = np.random.default_rng(14)
    en = model.energy()
    for k in range(4):
        p = PAPER if k == 0 else 10.0 ** rng.uniform(-0.5, 0.5, 10)
        if k:
            p[4] += _wheel_yaw_inertia(p)
        x0 = np.r_[0.0, 0.0, 0.0, rng.uniform(-0.5, 0.5), rng.uniform(-1, 1, 3)]
        u = rng.uniform(-2, 2, 2)
        xf = np.array(_work_integrator(actuation, 2.0, 41)(x0=np.r_[x0, 0.0], p=np.r_[u, p])["xf"])
        E = np.array([float(sum(np.array(en(xf[:7, j], p), dtype=float).ravel()))
                      for j in range(xf.shape[1])])
        E0 = float(sum(np.array(en(x0, p), dtype=float).ravel()))
        work = xf[7]
        scale = max(1.0, np.max(np.abs(work)), abs(E0))
        assert np.ptp(work) > 1e-2 * scale       # the torques did real work
        assert np.max(np.abs((E - E0) - work)) <= 1e-7 * scale
