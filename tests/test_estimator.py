"""The complementary estimator against the derived sensors (wip_imu, wip_encoders[_body]):
exact measurements must give the exact v, omega, theta_dot, and the odometry must
integrate the unicycle (wipcas/control/estimator.py)."""
import math

import numpy as np
import pytest

from wipcas.control import estimator as est
from wipcas.model import exported as model
from wipcas.model.params import Params

P = Params.paper()
DT = 1e-3
CPR = 4096.0


def _exact_meas(x, xdot, actuation, h=0.3):
    """The noise-free raw sample at state x: IMU from wip_imu, encoder increments over one
    sample from the encoder rate (un-quantised), as the loop would without sensor errors."""
    gyro, accel = model.imu()(x, xdot, P.as_vector(), h)
    rates = np.asarray(model.encoders(actuation)(x, P.as_vector())).ravel()
    dcount = rates * DT * CPR / (2 * math.pi)
    return np.concatenate([np.asarray(gyro).ravel(), np.asarray(accel).ravel(), dcount])


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_exact_sensors_give_exact_rates(actuation):
    rng = np.random.default_rng(3)
    F = est.function("complementary", actuation)
    q = est.Complementary(crossover_hz=0.5).param_vector(DT, CPR, P.r, P.d)
    plant = model.plant("derived", actuation)
    for _ in range(20):
        x = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3), rng.uniform(-0.4, 0.4),
                      rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)])
        xdot = np.asarray(plant(x, rng.uniform(-2, 2, 2), P.as_vector())).ravel()
        meas = _exact_meas(x, xdot, actuation)
        z = np.array([x[0], x[1], x[2], x[3]])          # tilt already right
        _, y_hat = F(z, meas, [0, 0], q)
        y_hat = np.asarray(y_hat).ravel()
        assert y_hat[6] == pytest.approx(x[6], abs=1e-12)           # theta_dot from gyro_y
        # omega from the gyro at the estimated tilt; at the true tilt it is exact (wip_imu's
        # gyro is phi' (-sin theta, 0, cos theta) + theta' (0, 1, 0))
        g = meas[:3]
        assert y_hat[5] == pytest.approx(g[2] * math.cos(y_hat[3]) - g[0] * math.sin(y_hat[3]),
                                         abs=1e-14)
        assert g[2] * math.cos(x[3]) - g[0] * math.sin(x[3]) == pytest.approx(x[5], abs=1e-12)
        # v: the wheel increments over the sample at the sample's rates (body: the pitch rate
        # is added back); exact for un-quantised counts
        assert y_hat[4] == pytest.approx(x[4], rel=1e-12, abs=1e-12)


def test_tilt_at_rest_and_init():
    th = 0.12
    x = np.array([0, 0, 0.3, th, 0, 0, 0])
    xdot = np.zeros(7)                                   # at rest: the accelerometer sees g
    meas = _exact_meas(x, xdot, "wheel")
    q = est.Complementary(crossover_hz=1.0).param_vector(DT, CPR, P.r, P.d)
    z0 = np.asarray(est.init_function("complementary")(meas, [1.0, 2.0, 0.3], q)).ravel()
    assert z0 == pytest.approx([1.0, 2.0, 0.3, th], abs=1e-12)
    z1, _ = est.function("complementary")(z0 + [0, 0, 0, 0.05], meas, [0, 0], q)
    # the tilt error decays by alpha per sample toward the accelerometer's angle
    tau = 1 / (2 * math.pi * 1.0)
    alpha = tau / (tau + DT)
    assert float(z1[3]) - th == pytest.approx(alpha * 0.05, rel=1e-9)


def test_odometry_drives_a_circle():
    """Constant v and omega (exact encoder increments, gyro yaw rate): the pose integrates to
    the circle of radius v/omega; the mid-heading rule steps the arc length v dt along the
    chord, a relative error (omega dt)^2 / 24 per step, so the position is off by about
    that fraction of the distance travelled."""
    v, w, n = 0.5, 0.25, 4000
    rates = np.array([v / P.r - w * P.d / (2 * P.r), v / P.r + w * P.d / (2 * P.r)])
    meas = np.array([0, 0, w, 0, 0, P.g, *(rates * DT * CPR / (2 * math.pi))])
    F = est.function("complementary")
    q = est.Complementary(crossover_hz=0.5).param_vector(DT, CPR, P.r, P.d)
    z = np.zeros(4)
    for _ in range(n):
        z, _ = F(z, meas, [0, 0], q)
    z = np.asarray(z).ravel()
    T = n * DT
    exact = [v / w * math.sin(w * T), v / w * (1 - math.cos(w * T)), w * T]
    assert z[2] == pytest.approx(exact[2], abs=1e-12)
    chord = (w * DT) ** 2 / 24 * v * T
    err = math.hypot(z[0] - exact[0], z[1] - exact[1])
    assert 0.5 * chord < err < 1.5 * chord


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match=r"estimator.crossover_hz = -1.*> 0"):
        est.Complementary(crossover_hz=-1)
    with pytest.raises(ValueError, match=r"estimator.crossover_hz = 600.*half the sample rate"):
        est.Complementary(crossover_hz=600).param_vector(DT, CPR, P.r, P.d)
    with pytest.raises(ValueError, match=r"estimator.kind = 'kalman'.*complementary"):
        est.function("kalman")
