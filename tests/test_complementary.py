"""Complementary filter (issue 16): wipcas.control.complementary, on wip_imu readings."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wipcas.control.complementary import complementary_step, steady_state_tilt_error
from wipcas.model import exported as model

P = np.array([3, 5, 1, 1.5, 1.5, 0.625, 0.5, 1, 1, 9.81])   # Section 6 vehicle (J_c = m_c r^2/2)
H, DT = 0.3, 1e-3


def _run(gyros, accels, f_c, bias=0.0, theta0=0.0):
    """The filter over a sequence of readings (CasADi mapaccum of the step): rows
    [theta_hat after step k, theta_dot_hat of step k]."""
    n = len(gyros)
    G = np.array(gyros, float).T + np.array([[0.0], [bias], [0.0]])
    A = np.array(accels, float).T
    run = complementary_step().mapaccum("run", n)
    th, thd = run(theta0, G, A, DT, f_c)
    return np.c_[np.array(th).ravel(), np.array(thd).ravel()]


def test_constant_tilt_with_gyro_bias_settles_at_bias_over_crossover():
    theta, b, f_c = 0.2, 0.02, 0.5
    x = np.array([0, 0, 0, theta, 0, 0, 0.0])
    g, a = (np.array(v).ravel() for v in model.imu()(x, np.zeros(7), P, H))
    n = 20000                                    # 20 s = 63 time constants
    est = _run([g] * n, [a] * n, f_c, bias=b, theta0=theta)
    e_ss = steady_state_tilt_error(b, f_c)
    assert e_ss == pytest.approx(b / (2 * math.pi * f_c))
    assert est[-1, 0] - theta == pytest.approx(e_ss, rel=1e-9)
    assert est[-1, 1] == pytest.approx(b)        # the rate estimate carries the bias itself
    # and halfway through the first time constant it is on the first-order curve
    tau = 1 / (2 * math.pi * f_c)
    k = int(round(tau / DT))
    alpha = tau / (tau + DT)
    assert est[k - 1, 0] - theta == pytest.approx(e_ss * (1 - alpha**k), rel=1e-9)


def _plant_trajectory(t_end=4.0):
    """The paper vehicle under a PD wheel torque (a test harness, not a controller of
    wipcas) and a sinusoidal disturbance: a bounded, moving trajectory near upright."""
    f = model.plant()
    x, t = ca.SX.sym("x", 7), ca.SX.sym("t")
    tau = 60 * x[3] + 15 * x[6] + 2 * x[4] + 3 * ca.sin(2 * math.pi * 0.7 * t)
    u = ca.vertcat(tau, tau)
    n = int(round(t_end / DT))
    grid = np.arange(1, n + 1) * DT
    F = ca.integrator("F", "cvodes", {"x": x, "t": t, "ode": f(x, u, P)}, 0.0, list(grid),
                      {"abstol": 1e-10, "reltol": 1e-10})
    x0 = np.array([0, 0, 0, 0.05, 0, 0, 0.0])
    xs = np.vstack([x0, np.array(F(x0=x0)["xf"]).T])
    us = ca.Function("u", [x, t], [u])
    ts = np.r_[0.0, grid]
    xdots = [np.array(f(xk, us(xk, tk), P)).ravel() for xk, tk in zip(xs, ts)]
    return ts, xs, np.array(xdots)


def test_bias_adds_bias_over_crossover_along_a_moving_trajectory():
    ts, xs, xdots = _plant_trajectory()
    assert np.max(np.abs(xs[:, 3])) < 0.3            # stays near upright
    imu = model.imu()
    reads = [imu(xk, xdk, P, H) for xk, xdk in zip(xs, xdots)]
    # the step at t_k reads the IMU at t_k and estimates theta(t_k+1)
    gyros = [np.array(g).ravel() for g, _ in reads][:-1]
    accels = [np.array(a).ravel() for _, a in reads][:-1]
    f_c, b = 1.0, 0.05
    clean = _run(gyros, accels, f_c, theta0=xs[0, 3])
    biased = _run(gyros, accels, f_c, bias=b, theta0=xs[0, 3])
    # without bias a low crossover follows theta much better than the accelerometer's tilt,
    # which carries the vehicle's own acceleration (the crossover filters it out); a higher
    # crossover lets more of it through (and leaves less bias error: the trade-off)
    raw = np.array([math.atan2(-a[0], a[2]) for a in accels[1:]]) - xs[1:-1, 3]
    errs = {fc: np.max(np.abs((_run(gyros, accels, fc, theta0=xs[0, 3])[:, 0] - xs[1:, 3])[1000:]))
            for fc in (0.1, 0.5)}
    assert errs[0.1] < 0.3 * np.max(np.abs(raw[1000:])) and errs[0.1] < errs[0.5]
    tau = 1 / (2 * math.pi * f_c)
    alpha = tau / (tau + DT)
    k = np.arange(1, len(ts))
    want = steady_state_tilt_error(b, f_c) * (1 - alpha**k)
    assert np.allclose(biased[:, 0] - clean[:, 0], want, rtol=1e-8, atol=1e-12)
    assert np.allclose(clean[:, 1], [g[1] for g in gyros])


def test_higher_crossover_leaves_less_bias_error():
    g, a, n = np.zeros(3), np.array([0, 0, 9.81]), 8000
    e = {fc: _run([g] * n, [a] * n, fc, bias=0.01)[-1, 0] for fc in (0.2, 0.8)}
    for fc, got in e.items():
        tau = 1 / (2 * math.pi * fc)
        assert got == pytest.approx(steady_state_tilt_error(0.01, fc) * (1 - (tau / (tau + DT))**n),
                                    rel=1e-9)
    assert e[0.2] > 3.99 * e[0.8]
