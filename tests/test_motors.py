"""DC motor model (issue 16): wipcas.model.motors."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from wipcas.model.motors import MOTOR_PARAM_NAMES, MotorParams, current, duty_for, functions, torque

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


def test_a_given_inductance_is_warned_with_its_lag_against_the_sample(tmp_path):
    """L is not modelled (quasi-static motor): a scenario file that gives it loads with a
    warning that names the field and the lag's size against the 1 ms sample, never silently;
    L/R beyond the sample says the model does not hold.  Without L: no warning."""
    import warnings
    from wipcas.io.config import load_scenario
    from wipcas.model.motors import lag_warning
    m = MotorParams(R=2.0, k_t=0.02, N=30.0, eta=0.9, V_bat=12.0, i_max=3.0, b=0.0,
                    tau_c=0.0, w_c=1.0)
    assert lag_warning(m, 1e-3) is None
    w = lag_warning(MotorParams(**{**m.__dict__, "L": 5e-4}), 1e-3)
    assert "[motors].L = 0.0005 H: not modelled" in w and "L/R = 0.25 ms is 0.25 of the 1 ms" in w
    assert "spans" not in w
    assert "spans 2.5 samples of 1 ms: the quasi-static model does not hold" in lag_warning(MotorParams(**{**m.__dict__, "L": 5e-3}), 1e-3)
    from pathlib import Path
    text = (Path(__file__).parents[1] / "scenarios" / "paper_sensors.toml").read_text()
    cfg = tmp_path / "l.toml"
    cfg.write_text(text.replace("delay_samples = 1", "delay_samples = 1\nL = 0.0001"))
    with pytest.warns(UserWarning, match=r"\[motors\]\.L = 0\.0001 H: not modelled.*L/R = 0\.4 ms"):
        sc = load_scenario(cfg)
    assert sc.motors.L == 1e-4
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario(Path(__file__).parents[1] / "scenarios" / "paper_sensors.toml")
