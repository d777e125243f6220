"""Derived sensors (issue 16): wip_imu and wip_encoders[_body] from derive/sensors.py.

Closed-form limits, an independent finite-difference check of the IMU along a plant
trajectory (the mount point's position and the body frame typed here in numpy), and the
generated C against the CasADi functions.  The MuJoCo comparison is in
test_validate_sensors.py and `make validate`."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from wipcas.model import exported as model

ROOT = Path(__file__).resolve().parent.parent
CDIR = ROOT / "generated" / "c"


def _p():
    return np.array([3, 5, 1, 1.5, 1.5, 0.625, 0.5, 1, 1, 9.81])


G = 9.81
H = 0.3


def _imu(x, xdot, h=H, p=None):
    g, a = model.imu()(np.asarray(x, float), np.asarray(xdot, float), _p() if p is None else p, h)
    return np.array(g).ravel(), np.array(a).ravel()


def _xd(vdot=0.0, omegadot=0.0, thetadd=0.0):
    return np.array([0, 0, 0, 0, vdot, omegadot, thetadd], float)


# ------------------------------------------------------------------ closed-form limits
def test_at_rest_upright_the_accelerometer_reads_plus_g_and_the_gyro_zero():
    x = np.zeros(7)
    xdot = np.array(model.plant()(x, np.zeros(2), _p())).ravel()
    gy, acc = _imu(x, xdot)
    assert np.allclose(gy, 0.0, atol=1e-15)
    assert np.allclose(acc, [0, 0, G], atol=1e-12)


@pytest.mark.parametrize("theta", [0.0, 0.4, -1.1])
def test_pure_pitch_rate_reads_on_gyro_y_with_centripetal_accel(theta):
    thd = 1.7
    gy, acc = _imu([0, 0, 0.2, theta, 0, 0, thd], _xd())
    assert np.allclose(gy, [0, thd, 0], atol=1e-14)
    # gravity's direction in b, and the centripetal h theta'^2 toward the axle (-z_b)
    assert np.allclose(acc, [-G * np.sin(theta), 0, G * np.cos(theta) - H * thd**2], atol=1e-12)


def test_tilt_at_rest_is_the_gravity_direction():
    theta = 0.3
    gy, acc = _imu([1, 2, 0.5, theta, 0, 0, 0], _xd())
    assert np.allclose(gy, 0.0, atol=1e-15)
    assert np.arctan2(-acc[0], acc[2]) == pytest.approx(theta, abs=1e-14)
    assert np.linalg.norm(acc) == pytest.approx(G, rel=1e-14)


def test_yaw_rate_on_a_tilted_body_projects_on_x_b_and_z_b():
    theta, w = 0.5, 2.0
    gy, _ = _imu([0, 0, 0, theta, 0, w, 0], _xd())
    assert np.allclose(gy, [-w * np.sin(theta), 0, w * np.cos(theta)], atol=1e-14)


def test_forward_acceleration_and_turning_upright():
    a, v, w = 1.5, 2.0, 0.7
    _, acc = _imu([0, 0, 0, 0, v, w, 0], _xd(vdot=a))
    # forward acceleration on x_b, centripetal v*omega to the left (+y_b), gravity on z_b
    assert np.allclose(acc, [a, v * w, G], atol=1e-12)


def test_pitch_acceleration_moves_with_height():
    _, a0 = _imu([0, 0, 0, 0, 0, 0, 0], _xd(thetadd=2.0), h=0.0)
    _, a1 = _imu([0, 0, 0, 0, 0, 0, 0], _xd(thetadd=2.0), h=0.5)
    assert np.allclose(a0, [0, 0, G]) and np.allclose(a1, [1.0, 0, G])


def test_imu_reads_only_the_accelerations_of_xdot():
    x = np.array([0.1, -0.2, 0.3, 0.2, 0.5, 0.4, -0.3])
    xd = np.array([9, 9, 9, 9, 0.7, -0.2, 1.1], float)
    xd2 = xd.copy()
    xd2[:4] = [-3, 4, 5, -6]
    assert np.allclose(np.r_[_imu(x, xd)], np.r_[_imu(x, xd2)], rtol=0, atol=0)


# ------------------------------------------------------------------ encoders
@pytest.mark.parametrize("x", [[0, 0, 0, 0.2, 1.0, 0.5, -0.8], [1, 2, 3, -0.4, -0.3, 2.0, 1.5]])
def test_encoders_wheel_are_the_wheel_rates_and_body_are_relative_to_the_body(x):
    x, p = np.array(x, float), _p()
    r, d = p[6], p[8]
    wheel = np.array(model.encoders("wheel")(x, p)).ravel()
    body = np.array(model.encoders("body")(x, p)).ravel()
    assert np.allclose(wheel, np.array(model.wheel_rates()(x, p)).ravel(), rtol=0, atol=1e-15)
    v, w, thd = x[4], x[5], x[6]
    assert np.allclose(wheel, [(v - w * d / 2) / r, (v + w * d / 2) / r], atol=1e-14)
    assert np.allclose(body, wheel - thd, atol=1e-14)


def test_encoders_reject_an_unknown_actuation():
    with pytest.raises(ValueError, match="vehicle.actuation"):
        model.encoders("chassis")


# ------------------------------------------------------------------ finite differences
def _frame(phi, theta):
    cz, sz, cy, sy = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return Rz @ Ry


def _mount(xs, h):
    """Position of the IMU: axle midpoint (x, y, 0) + h along the pendulum axis."""
    return np.array([_frame(s[2], s[3]) @ [0, 0, h] + [s[0], s[1], 0] for s in xs])


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_imu_equals_finite_differences_along_a_plant_trajectory(actuation):
    """gyro = vee(R^T R'), accel = R^T (p'' + (0, 0, g)) by central differences of the
    numerically integrated trajectory (frame and mount point typed here independently)."""
    p = _p()
    f = model.plant("derived", actuation)
    x, t = ca.SX.sym("x", 7), ca.SX.sym("t")
    u = ca.vertcat(0.4 * ca.sin(3 * t) + 0.1, -0.3 * ca.cos(2 * t))
    dt, n = 1e-3, 600
    grid = np.arange(1, n + 1) * dt
    F = ca.integrator("F", "cvodes", {"x": x, "t": t, "ode": f(x, u, p)}, 0.0, list(grid),
                      {"abstol": 1e-13, "reltol": 1e-13})
    x0 = np.array([0.0, 0.0, 0.3, 0.3, 0.5, 1.2, -0.5])
    xs = np.vstack([x0, np.array(F(x0=x0)["xf"]).T])
    pos = _mount(xs, H)
    R = [_frame(s[2], s[3]) for s in xs]
    worst_g, worst_a = 0.0, 0.0
    for k in range(1, n, 37):
        Rd = (R[k + 1] - R[k - 1]) / (2 * dt)
        W = R[k].T @ Rd
        gyro_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        acc_fd = R[k].T @ ((pos[k + 1] - 2 * pos[k] + pos[k - 1]) / dt**2 + [0, 0, G])
        uk = [0.4 * np.sin(3 * k * dt) + 0.1, -0.3 * np.cos(2 * k * dt)]
        xdot = np.array(f(xs[k], uk, p)).ravel()
        gy, acc = _imu(xs[k], xdot)
        worst_g = max(worst_g, np.max(np.abs(gy - gyro_fd)))
        worst_a = max(worst_a, np.max(np.abs(acc - acc_fd)))
    assert worst_g < 1e-5 and worst_a < 1e-4, (worst_g, worst_a)


# ------------------------------------------------------------------ generated C
SENSOR_C = ["wip_imu", "wip_encoders", "wip_encoders_body"]


def _c_call(lib, name, inputs, n_out_sizes):
    DoubleP = ctypes.POINTER(ctypes.c_double)
    sz = [ctypes.c_int() for _ in range(4)]
    assert getattr(lib, f"{name}_work")(*[ctypes.byref(v) for v in sz]) == 0
    bufs = [np.ascontiguousarray(np.atleast_1d(np.asarray(a, float))) for a in inputs]
    outs = [np.zeros(k) for k in n_out_sizes]
    arg = (DoubleP * max(sz[0].value, len(bufs)))(*[b.ctypes.data_as(DoubleP) for b in bufs])
    res = (DoubleP * max(sz[1].value, len(outs)))(*[o.ctypes.data_as(DoubleP) for o in outs])
    iw = (ctypes.c_int * max(sz[2].value, 1))()
    w = (ctypes.c_double * max(sz[3].value, 1))()
    fn = getattr(lib, name)
    fn.restype = ctypes.c_int
    assert fn(arg, res, iw, w, 0) == 0
    return outs


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
@pytest.mark.parametrize("name", SENSOR_C)
def test_generated_c_equals_casadi(tmp_path, name):
    so = tmp_path / f"{name}.so"
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror",
                          "-Wno-unused-parameter", "-O2", "-shared", "-fPIC", "-o", str(so),
                          str(CDIR / f"{name}.c"), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    lib = ctypes.CDLL(str(so))
    f = model.load(name)
    rng = np.random.default_rng(16)
    worst = 0.0
    for _ in range(50):
        args = {"x": rng.uniform(-2, 2, 7), "xdot": rng.uniform(-3, 3, 7),
                "p": rng.uniform(0.2, 3.0, 10), "h": rng.uniform(0, 1)}
        ins = [args[a] for a in f.name_in()]
        got = _c_call(lib, name, ins, [f.numel_out(i) for i in range(f.n_out())])
        want = f(*ins)
        want = want if isinstance(want, tuple) else (want,)
        for g_, w_ in zip(got, want):
            w_ = np.array(w_).ravel()
            worst = max(worst, np.max(np.abs(g_ - w_)) / max(1.0, np.max(np.abs(w_))))
    assert worst <= 1e-13, worst


# ------------------------------------------------------------------ MuJoCo (short runs)
def _short_case(name, t_end=0.3, actuation="wheel"):
    from wipcas.analysis import validate as V
    c = next(c for c in V.CASES if c.name == name)
    return V.Case(c.name, c.x0, t_end, c.torque, actuation)


@pytest.mark.parametrize("name, actuation", [("falling from a tilt", "wheel"),
                                             ("constant torques", "body")])
def test_mujoco_sensors_agree_with_wip_imu_to_the_step(name, actuation):
    """MuJoCo's gyro/accelerometer on a site h above the axle, wheel gyros and hinge
    jointvel agree with wip_imu / wip_encoders[_body]; halving MuJoCo's step halves the
    deviation (semi-implicit Euler, first order); a sign error in the specific force
    (gravity added instead of subtracted) or the wrong encoder is far outside."""
    pytest.importorskip("mujoco")
    from wipcas.analysis import validate as V
    veh, case = V.RigidVehicle(), _short_case(name, actuation=actuation)
    t, _, s1 = V.run_mujoco(veh, case, 1e-4, sensors=True)
    _, _, s2 = V.run_mujoco(veh, case, 5e-5, sensors=True)
    der = V.run_model(veh.params(), case, t)
    md = V.model_sensors(veh.params(), case, t, der)
    d1, d2 = V.sensor_deviations(md, s1, t), V.sensor_deviations(md, s2, t)
    for q in V.SENSORS:
        assert d1[q] <= V.SENSOR_THRESHOLDS[q], (q, d1[q])
        assert d1[q] / d2[q] > 1.5, (q, d1[q], d2[q])
    wrong = md.copy()
    # gravity's direction in b is (-sin(theta), 0, cos(theta)): flip its sign
    wrong[:, 3:6] -= 2 * veh.g * np.c_[-np.sin(der[:, 3]), 0 * der[:, 3], np.cos(der[:, 3])]
    assert V.sensor_deviations(wrong, s1, t)["accel"] > 100 * V.SENSOR_THRESHOLDS["accel"]
    swapped = md.copy()
    swapped[:, 6:8] = md[:, 8:10]          # body-relative rates where absolute ones belong
    if np.max(np.abs(der[:, 6])) > 0.1:
        assert V.sensor_deviations(swapped, s1, t)["enc_wheel"] > V.SENSOR_THRESHOLDS["enc_wheel"]


def test_mujoco_accelerometer_at_rest_reads_plus_g_in_the_site_frame():
    """Sign and frame convention of MuJoCo's accelerometer: specific force, +g up, after the
    soft contact has settled (the reason for ACCEL_SETTLE)."""
    pytest.importorskip("mujoco")
    from wipcas.analysis import validate as V
    veh = V.RigidVehicle()
    case = V.Case("rest", (0, 0, 0, 0, 0, 0, 0), 0.05)
    t, _, s = V.run_mujoco(veh, case, 1e-4, sensors=True)
    assert np.allclose(s[0, 3:6], 0.0, atol=1e-9)           # t = 0: contact carries nothing yet
    settled = s[t >= V.ACCEL_SETTLE, 3:6]
    assert np.allclose(settled, [0, 0, veh.g], atol=2e-3)
