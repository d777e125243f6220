"""DC motor model (issue 16): wipcas.model.motors."""
from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from wipcas.model.motors import (MOTOR_PARAM_NAMES, MotorParams, current, duty_for, functions,
                                 lag_coefficients, lagged_duty, torque)

#: a geared 12 V motor of a small balancing robot (30:1, 2.5 ohm, k_t 0.02 N*m/A, 3 A driver)
MP = MotorParams(R=2.5, k_t=0.02, N=30.0, eta=0.8, V_bat=12.0, i_max=3.0, b=1e-3, tau_c=0.01,
                 w_c=0.05, L=1e-3)
IDEAL = MotorParams(R=2.5, k_t=0.02, N=30.0, eta=1.0, V_bat=12.0, i_max=100.0, b=0.0, tau_c=0.0,
                    w_c=0.05)


def f(x):
    return float(ca.DM(x))


def test_stall_torque_is_limited_by_the_current_limit():
    # V/R = 4.8 A > i_max = 3 A
    assert f(torque(1.0, 0.0, MP)) == pytest.approx(0.8 * 30 * 0.02 * 3.0, rel=1e-12)
    assert MP.stall_torque == pytest.approx(f(torque(1.0, 0.0, MP)))
    assert f(torque(1.0, 0.0, IDEAL)) == pytest.approx(30 * 0.02 * 12.0 / 2.5, rel=1e-12)
    assert f(torque(-1.0, 0.0, MP)) == pytest.approx(-MP.stall_torque)


def test_no_load_rate_and_back_emf():
    w0 = IDEAL.no_load_rate
    assert w0 == pytest.approx(12.0 / (0.02 * 30))
    assert f(torque(1.0, w0, IDEAL)) == pytest.approx(0.0, abs=1e-12)
    # linear torque-speed line between stall and no load
    assert f(torque(1.0, w0 / 2, IDEAL)) == pytest.approx(IDEAL.stall_torque / 2, rel=1e-12)
    # driven beyond no-load speed the motor brakes
    assert f(torque(1.0, 1.2 * w0, IDEAL)) < 0


def test_duty_is_clipped_and_saturation_at_speed_limits_torque():
    assert f(torque(3.0, 5.0, MP)) == f(torque(1.0, 5.0, MP))
    w = 0.9 * MP.no_load_rate
    big = 10 * MP.stall_torque
    assert f(duty_for(big, w, MP)) == 1.0
    # the torque available at speed is far below the stall torque: voltage, not a constant, limits it
    assert f(torque(duty_for(big, w, MP), w, MP)) < 0.2 * MP.stall_torque
    assert f(current(duty_for(-big, 0.0, MP), 0.0, MP)) == pytest.approx(-MP.i_max)


@pytest.mark.parametrize("rate", [-8.0, -0.5, 0.0, 0.02, 3.0, 10.0])
def test_inverse_of_forward_within_the_unsaturated_range(rate):
    for tau in np.linspace(-0.6, 0.6, 13):
        d = f(duty_for(tau, rate, MP))
        i = f(current(d, rate, MP))
        if abs(d) < 1 and abs(i) < MP.i_max:
            assert f(torque(d, rate, MP)) == pytest.approx(tau, abs=1e-12)


def test_friction_opposes_the_rate():
    assert f(torque(0.0, 2.0, MP)) < 0 < f(torque(0.0, -2.0, MP))   # back-EMF and friction brake
    mp0 = MotorParams(**{**MP.__dict__, "R": 1e6})      # no current: friction only
    assert f(torque(0.0, 2.0, mp0)) == pytest.approx(-(1e-3 * 2.0 + 0.01 * np.tanh(2.0 / 0.05)), rel=1e-4)


def test_casadi_functions_take_symbolic_parameters():
    ft, fd = functions()
    assert ft.name_in() == ["duty", "rate", "mp"] and fd.name_in() == ["tau", "rate", "mp"]
    mp = ca.SX.sym("mp", len(MOTOR_PARAM_NAMES))
    expr = ft(0.5, 1.0, mp)
    assert ca.depends_on(expr, mp)
    assert float(ft(0.5, 1.0, MP.as_vector())) == pytest.approx(f(torque(0.5, 1.0, MP)))
    # differentiable in the duty (for the closed-loop graph later)
    d = ca.SX.sym("d")
    J = ca.Function("J", [d], [ca.jacobian(ft(d, 0.0, IDEAL.as_vector()), d)])
    assert float(J(0.1)) == pytest.approx(30 * 0.02 * 12 / 2.5, rel=1e-12)


@pytest.mark.parametrize("field, value, match", [
    ("R", 0.0, "motors.R = 0.0: must be > 0"), ("eta", 1.2, r"in \(0, 1\]"),
    ("N", 0.5, ">= 1"), ("b", -1.0, ">= 0"), ("V_bat", float("nan"), "finite"),
    ("L", -1e-3, ">= 0"),
])
def test_bad_motor_parameters_are_named(field, value, match):
    with pytest.raises(ValueError, match=match):
        MotorParams(**{**MP.__dict__, field: value})


def test_wrong_parameter_vector_length_is_named():
    with pytest.raises(ValueError, match="expected 9"):
        torque(0.5, 0.0, np.zeros(5))


def test_lag_coefficients_are_the_exact_first_order_response():
    m = MotorParams(R=2.0, k_t=0.02, N=30.0, eta=0.9, V_bat=12.0, i_max=3.0, b=0.0,
                    tau_c=0.0, w_c=1.0)
    assert lag_coefficients(None, 1e-3) == lag_coefficients(m, 1e-3) == (0.0, 0.0)
    assert lag_coefficients(replace(m, L=0.0), 1e-3) == (0.0, 0.0)
    a, b = lag_coefficients(replace(m, L=4e-3), 1e-3)   # tau_e 2 ms
    assert a == pytest.approx(math.exp(-0.5), rel=1e-15)
    assert b == pytest.approx(2.0 * (1 - math.exp(-0.5)), rel=1e-15)
    # no lag: the clipped duty, twice
    assert [float(v) for v in lagged_duty(1.7, 0.3, 0.0, 0.0)] == [1.0, 1.0]


@pytest.mark.parametrize("L", [2e-4, 2e-3, 2e-2])           # tau_e 0.1, 1, 10 ms at R = 2
def test_lagged_duty_gives_the_rl_circuits_sample_mean_current_at_constant_rate(L):
    """At a constant wheel rate (constant back-EMF) and a duty held per sample, the motor's
    current obeys L i' = V - k_e N rate - R i exactly; the torque the plant integrates is
    the current's mean over each sample.  The lag's sample-mean duty in the quasi-static
    current gives that mean, for time constants below, at and above the 1 ms sample."""
    from scipy.integrate import solve_ivp
    m = MotorParams(R=2.0, k_t=0.02, N=30.0, eta=0.9, V_bat=12.0, i_max=1e3, b=0.0,
                    tau_c=0.0, w_c=1.0, L=L)
    dt, rate = 1e-3, 3.0
    emf = m.k_t * m.N * rate
    a, b = lag_coefficients(m, dt)
    duties = np.random.default_rng(4).uniform(-1.4, 1.4, 40)    # some beyond the clip
    i0 = -emf / m.R                       # at rest before: duty 0 for a long time
    f = 0.0
    for k, u in enumerate(duties):
        V = float(np.clip(u, -1, 1)) * m.V_bat
        sol = solve_ivp(lambda t, y: [(V - emf - m.R * y[0]) / m.L, y[0]], (0, dt),
                        [i0, 0.0], rtol=1e-12, atol=1e-15)
        i0, mean_true = sol.y[0, -1], sol.y[1, -1] / dt
        f_mean, f = lagged_duty(u, f, a, b)
        mean_model = float(current(float(f_mean), rate, m))
        assert mean_model == pytest.approx(mean_true, rel=1e-7, abs=1e-9), k
        assert float(current(float(f), rate, m)) == pytest.approx(i0, rel=1e-7, abs=1e-9), k
