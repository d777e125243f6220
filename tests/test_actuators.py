"""The sensor loop's plant step (wipcas/sim/actuators.py): the ideal-torque variant equals
wip_plant_step on x, the encoder angles integrate wip_encoders, and the motor variant's
torque is the DC motor's at the encoder rate (back-EMF)."""
import numpy as np
import pytest

from wipcas.model import exported as model
from wipcas.model import motors
from wipcas.model.params import Params
from wipcas.sim import actuators, discrete

P = Params.paper().as_vector()
MP = motors.MotorParams(R=1.2, k_t=0.02, N=30, eta=0.8, V_bat=12, i_max=5, b=1e-3,
                        tau_c=5e-3, w_c=0.5)
X0 = np.array([0.1, -0.2, 0.3, 0.05, 0.4, 0.2, -0.3, 0.0, 0.0])


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_ideal_torque_step_is_the_plant_step(actuation):
    F = actuators.step_function(False, actuation)
    G = discrete.plant_step_function(plant=model.plant("derived", actuation))
    u = np.array([0.7, -0.4])
    xa = np.asarray(F(X0, u, P, MP.as_vector(), 1e-3)).ravel()
    x = np.asarray(G(X0[:7], u, P, 1e-3)).ravel()
    assert np.array_equal(xa[:7], x)          # the appended states do not feed back
    enc = model.encoders(actuation)
    rate0, rate1 = (np.asarray(enc(z, P)).ravel() for z in (X0[:7], x))
    # the integral of the encoder rate over the step: the trapezoid to O(dt^3)
    assert xa[7:] == pytest.approx((rate0 + rate1) / 2 * 1e-3, rel=1e-6)
    assert not np.allclose(rate0, rate1, rtol=1e-5)     # the rate does change over the step


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_motor_torque_uses_the_encoder_rate(actuation):
    f = actuators.rates_function(True, actuation)
    duty = np.array([0.3, -0.5])
    _, tau, cur = f(X0, duty, P, MP.as_vector())
    rate = np.asarray(model.encoders(actuation)(X0[:7], P)).ravel()
    want = [float(motors.torque(d, w, MP)) for d, w in zip(duty, rate)]
    assert np.asarray(tau).ravel() == pytest.approx(want, rel=1e-12)
    assert np.asarray(cur).ravel() == pytest.approx(
        [float(motors.current(d, w, MP)) for d, w in zip(duty, rate)], rel=1e-12)
    # back-EMF: at the same duty a faster wheel gets less torque
    fast = X0.copy()
    fast[4] += 1.0
    _, tau_fast, _ = f(fast, duty, P, MP.as_vector())
    assert float(tau_fast[0]) < float(tau[0])
