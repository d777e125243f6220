"""A simulated run for the estimator tests (tests/test_ekf.py): the paper vehicle balanced by
an LQR on its TRUE state while tracking an oscillating speed and yaw-rate reference (so the
body accelerates), with the loop's sensor model (core16.md): wip_imu at t_k- plus seeded
white noise and a constant gyro bias, encoder counts floor(angle * cpr / 2 pi) of the
integrated wip_encoders.  The estimators run open loop on these readings, several noise
realisations side by side (the truth does not depend on the noise)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from wipcas.control import lqr
from wipcas.model import exported as model
from wipcas.model.params import Params
from wipcas.sim import actuators

P = Params.paper()
DT = 1e-3
CPR = 4096.0
H = 0.3
GYRO_STD = 0.005          # rad/s per sample
ACCEL_STD = 0.05          # m/s^2 per sample


@dataclass(frozen=True)
class FakeSensors:
    """The attributes Ekf.param_vector reads from [sensors] (std-per-sample form)."""

    imu_height: float = H
    encoder_cpr: float = CPR
    gyro_bias_walk: float = 0.0
    imu_rate_hz: float = 1000.0
    gyro_noise: float | None = GYRO_STD
    gyro_noise_density: float | None = None
    accel_noise: float | None = ACCEL_STD
    accel_noise_density: float | None = None


@dataclass
class Run:
    t: np.ndarray        # (K,)
    X: np.ndarray        # (K, 7) the true state at t_k
    U: np.ndarray        # (K, 2) the torque commanded at t_k (applied over [t_k, t_k+1])
    meas: np.ndarray     # (M, K, 8) the raw samples, dcount at k = 0 is 0


def truth(T: float, accel: float = 1.0):
    """(t, X, U, XDE): the true run (X the state at t_k, U the torque applied over
    [t_k, t_k+1], XDE = [xdot (7), encoder angles (2)] at t_k-), speed reference
    v_ref = (accel / w) sin(w t), w = 2 pi 0.5 rad/s (peak acceleration ``accel`` m/s^2),
    yaw-rate reference 0.5 sin(2 pi 0.3 t) rad/s; the LQR of wipcas.control.lqr on the
    true state.  One mapaccum call."""
    A, B = lqr.linearisation(P.as_vector(), "wheel")      # z = [v, theta, theta_dot, omega]
    S = scipy.linalg.solve_continuous_are(A, B, np.diag([1.0, 10.0, 1.0, 1.0]), np.eye(2))
    K = B.T @ S                                          # R = I
    f = actuators.rates_function(False, "wheel")
    step = actuators.step_function(False, "wheel")
    p, mp = ca.DM(P.as_vector()), ca.DM.zeros(9)
    xa, tk = ca.SX.sym("xa", 9), ca.SX.sym("t")
    wv = 2 * math.pi * 0.5
    v_ref = accel / wv * ca.sin(wv * tk)
    w_ref = 0.5 * ca.sin(2 * math.pi * 0.3 * tk)
    e = ca.vertcat(xa[4] - v_ref, xa[3], xa[6], xa[5] - w_ref)
    u = -ca.mtimes(ca.DM(K), e)
    one = ca.Function("one", [xa, tk], [step(xa, u, p, mp, DT), u])
    n = int(round(T / DT)) + 1
    t = np.arange(n) * DT
    x0 = np.zeros(9)
    x0[3] = 0.02
    nxt, U = one.mapaccum(n)(x0, t.reshape(1, -1))
    XA = np.column_stack([x0, np.asarray(nxt)[:, :-1]]).T       # xa at t_k
    U = np.asarray(U).T
    # the rates at t_k- are those with the previous sample's torque (0 at k = 0)
    U_prev = np.vstack([np.zeros((1, 2)), U[:-1]])
    xad = np.asarray(f.map(n)(XA.T, U_prev.T, p, mp)[0]).T
    return t, XA[:, :7], U, np.column_stack([xad[:, :7], XA[:, 7:9]])


def sensors(t, X, XDE, M: int, seed: int, bias=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(M, K, 8) raw samples of M noise realisations (seeded)."""
    imu = model.imu()
    n = len(t)
    g, a = imu.map(n)(X.T, XDE[:, :7].T, P.as_vector(), H)
    G, A = np.asarray(g).T, np.asarray(a).T
    counts = np.floor(XDE[:, 7:9] * CPR / (2 * math.pi))
    dcount = np.vstack([np.zeros((1, 2)), np.diff(counts, axis=0)])
    rng = np.random.Generator(np.random.PCG64(seed))
    out = np.zeros((M, n, 8))
    for m in range(M):
        out[m, :, 0:3] = G + np.asarray(bias) + GYRO_STD * rng.standard_normal((n, 3))
        out[m, :, 3:6] = A + ACCEL_STD * rng.standard_normal((n, 3))
        out[m, :, 6:8] = dcount
    return out


def run_estimator(F, F0, meas, U, q, pose0) -> tuple[np.ndarray, np.ndarray]:
    """(Y_hat (M, K, 7), Z (M, K, nz)): the estimator over every realisation as the loop
    calls it (init at k = 0, then a step every k with the previous command), one
    mapaccum call per realisation."""
    M, n, _ = meas.shape
    acc = F.mapaccum(n)
    U_prev = np.vstack([np.zeros((1, 2)), U[:-1]]).T
    Q = np.repeat(np.asarray(q, dtype=float).reshape(-1, 1), n, axis=1)
    Y, Z = np.zeros((M, n, 7)), None
    for m in range(M):
        z0 = np.asarray(F0(meas[m, 0], pose0, q)).ravel()
        zs, ys = acc(z0, meas[m].T, U_prev, Q)
        if Z is None:
            Z = np.zeros((M, n, z0.size))
        Z[m], Y[m] = np.asarray(zs).T, np.asarray(ys).T
    return Y, Z
