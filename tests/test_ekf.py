"""The EKF kind of [estimator] (wipcas/control/ekf.py): its model is the simulator's (a
noise-free sample leaves the estimate on the true state), its covariance stays symmetric
and positive, its error is consistent with that covariance (NEES), it beats the
complementary filter under accelerations and learns a gyro bias, and its generated C
equals the CasADi VM."""
import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy import stats

sys.path.insert(0, str(Path(__file__).parent))
import ekf_trajectory as tr  # noqa: E402

from wipcas.control import ekf  # noqa: E402
from wipcas.control import estimator as est  # noqa: E402
from wipcas.model import exported as model  # noqa: E402
from wipcas.sim import actuators  # noqa: E402

EKF = est.Ekf(accel_process_std=0.05, yaw_process_std=0.05, pitch_process_std=0.2,
              init_tilt_std=0.05, init_speed_std=0.1, init_rate_std=0.05, gyro_bias_std=0.02)
Q = EKF.param_vector(tr.DT, tr.FakeSensors(), tr.P)
DIAG = [ekf._IU.index((i, i)) for i in range(ekf.N_X)]


def _covariances(Z):
    """P (..., 12, 12) from states Z (..., 90), as ekf.covariance unpacks one."""
    out = np.zeros(Z.shape[:-1] + (ekf.N_X, ekf.N_X))
    for k, (i, j) in enumerate(ekf._IU):
        out[..., i, j] = out[..., j, i] = Z[..., ekf.N_X + k]
    return out


def test_covariances_unpack_as_ekf_does():
    z = np.random.default_rng(0).standard_normal(ekf.N_Z)
    assert np.array_equal(_covariances(z), np.array(ekf.covariance(z)))


def test_interface():
    F, F0 = est.function("ekf", "body"), est.init_function("ekf", "body")
    assert F.name() == "wip_estimator_ekf_body" and F0.name() == "wip_estimator_ekf_init_body"
    assert F.size_in(0) == (ekf.N_Z, 1) == (len(est.state_names("ekf")), 1)
    assert F.size_in(3) == (len(est.param_names("ekf")), 1) == (len(Q), 1)
    assert F.size_out(1) == (7, 1) and F0.size_out(0) == (ekf.N_Z, 1)
    assert est.Ekf.kind is est.EstimatorKind.EKF


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_a_noise_free_sample_leaves_the_estimate_on_the_truth(actuation):
    """From the true state, with the readings the simulator would give one RK4 step later
    (wip_imu with the plant's xdot at the new state and the held torque; the encoders'
    RK4-integrated turn as the count difference), every innovation vanishes: the estimate
    is the simulator's step.  A wrong model (accel with u = 0, xdot of the old state, the
    bias with the wrong sign, a body encoder read as a wheel one) moves it."""
    rng = np.random.default_rng(5)
    F = est.function("ekf", actuation)
    plant, step = model.plant("derived", actuation), actuators.step_function(False, actuation)
    p = tr.P.as_vector()
    for _ in range(5):
        x = np.array([*rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3), *rng.uniform(-1, 1, 3)])
        u, b = rng.uniform(-2, 2, 2), rng.uniform(-0.02, 0.02, 3)
        xa = np.asarray(step(np.r_[x, 0, 0], u, p, np.zeros(9), tr.DT)).ravel()
        xn = xa[:7]
        gyro, accel = model.imu()(xn, plant(xn, u, p), p, tr.H)
        dcount = xa[7:9] * tr.CPR / (2 * math.pi)           # un-quantised
        meas = np.r_[np.asarray(gyro).ravel() + b, np.asarray(accel).ravel(), dcount]
        P0 = np.diag([1e-4] * 7 + [1e-4] * 3 + [1 / 12] * 2)
        z = np.r_[x, b, 0.5, 0.5, [P0[i, j] for i, j in ekf._IU]]
        zn, y = F(z, meas, u, Q)
        zn = np.asarray(zn).ravel()
        assert np.asarray(y).ravel() == pytest.approx(xn, abs=1e-11)
        assert zn[7:12] == pytest.approx(np.r_[b, 0.5, 0.5], abs=1e-11)


def test_covariance_stays_symmetric_and_positive_and_shrinks():
    t, X, U, XDE = tr.truth(0.3)
    meas = tr.sensors(t, X, XDE, 1, seed=2)
    _, Z = tr.run_estimator(est.function("ekf"), est.init_function("ekf"), meas, U, Q, X[0, :3])
    for k in (1, 50, len(t) - 1):
        P = np.array(ekf.covariance(Z[0, k]))
        assert np.array_equal(P, P.T)
        eig = np.linalg.eigvalsh(P)
        # the pose starts exact (P0 = 0 there) and the lateral position y learns nothing
        # while the vehicle stands: semi-definite to rounding in that direction
        assert eig.min() > -1e-14 * eig.max()
        assert np.all(np.diag(P)[3:] > 0)
    # the tilt and the pitch-rate bias are learnt: their variances fall below the prior's
    assert Z[0, -1, 12 + DIAG[3]] < 0.05 * EKF.init_tilt_std ** 2
    assert Z[0, -1, 12 + DIAG[8]] < 0.5 * EKF.gyro_bias_std ** 2


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match=r"estimator.pitch_process_std = -1.*> 0"):
        est.Ekf(accel_process_std=0.05, yaw_process_std=0.05, pitch_process_std=-1,
                init_tilt_std=0.05, init_speed_std=0.1, init_rate_std=0.05, gyro_bias_std=0.02)
    with pytest.raises(ValueError, match=r"sensors.gyro_noise = 0.*EKF needs a noise std > 0"):
        EKF.param_vector(tr.DT, tr.FakeSensors(gyro_noise=0.0), tr.P)
    with pytest.raises(ValueError, match=r"sensors.encoder_cpr = -4"):
        EKF.param_vector(tr.DT, tr.FakeSensors(encoder_cpr=-4), tr.P)
    dens = tr.FakeSensors(gyro_noise=None, gyro_noise_density=1e-4)
    assert EKF.param_vector(tr.DT, dens, tr.P)[3] == pytest.approx((1e-4 * math.sqrt(1000)) ** 2)


# --- a long run: 5 s of the paper vehicle tracking an oscillating speed and yaw rate ----

M_RUNS = 4


@pytest.fixture(scope="module")
def long_run():
    bias = (0.01, 0.02, -0.01)
    t, X, U, XDE = tr.truth(5.0, accel=3.0)
    out = {"t": t, "X": X, "b_true": bias}
    for name, b in (("clean", (0.0, 0.0, 0.0)), ("bias", bias)):
        meas = tr.sensors(t, X, XDE, M_RUNS, seed=7, bias=b)
        out[name] = tr.run_estimator(est.function("ekf"), est.init_function("ekf"), meas,
                                     U, Q, X[0, :3])
        qc = est.Complementary(crossover_hz=0.5).param_vector(tr.DT, tr.CPR, tr.P.r, tr.P.d)
        out[name + "_cf"] = tr.run_estimator(est.function("complementary"),
                                             est.init_function("complementary"), meas, U, qc,
                                             X[0, :3])
    return out


@pytest.mark.slow
def test_nees_is_consistent(long_run):
    """The time average (after 1 s) of the M-run average NEES of the dynamic states and
    biases [theta, v, omega, theta_dot, b (3)] lies in the chi-square 95 % band of M n
    degrees of freedom (divided by M).  The pose x is left out: the encoder quantisation of
    one deterministic trajectory is not white (docs/estimator.md reports its ratio)."""
    X, (Y, Z) = long_run["X"], long_run["clean"]
    idx = [3, 4, 5, 6, 7, 8, 9]
    E = np.concatenate([Y - X[None], Z[:, :, 7:10]], axis=2)[:, :, idx[:4] + [7, 8, 9]]
    ks = np.arange(1000, len(long_run["t"]), 5)
    P = _covariances(Z[:, ks])[..., idx, :][..., idx]             # (M, len(ks), n, n)
    Ek = E[:, ks]
    nees = np.einsum("mki,mki->mk", Ek, np.linalg.solve(P, Ek[..., None])[..., 0])
    avg = nees.mean(axis=0).mean()
    n = len(idx)
    lo, hi = stats.chi2.ppf([0.025, 0.975], M_RUNS * n) / M_RUNS
    assert lo < avg < hi, (lo, avg, hi)


@pytest.mark.slow
def test_beats_the_complementary_filter_under_accelerations(long_run):
    X = long_run["X"]
    s = slice(1000, None)
    err = np.sqrt(((long_run["clean"][0] - X[None])[:, s] ** 2).mean(axis=(0, 1)))
    err_cf = np.sqrt(((long_run["clean_cf"][0] - X[None])[:, s] ** 2).mean(axis=(0, 1)))
    # measured: theta 2.4e-4 vs 2.3e-3 rad (10x), v 2e-4 vs 0.18 m/s (quantised odometry)
    assert err[3] < err_cf[3] / 5
    assert err[4] < err_cf[4] / 100
    assert err[6] < err_cf[6] / 3


@pytest.mark.slow
def test_gyro_bias_is_learnt(long_run):
    """With b = (0.01, 0.02, -0.01) rad/s the complementary filter's tilt moves by its
    known b_y / (2 pi f_c) = 6.4 mrad; the EKF estimates b and its tilt error stays near
    the bias-free one."""
    X, b = long_run["X"], np.array(long_run["b_true"])
    last = slice(-1000, None)
    Yb, Zb = long_run["bias"]
    shift_cf = (long_run["bias_cf"][0] - long_run["clean_cf"][0])[:, last, 3].mean()
    assert shift_cf == pytest.approx(b[1] / (2 * math.pi * 0.5), rel=0.02)
    ekf_err = np.abs((Yb - X[None])[:, last, 3]).mean()
    assert ekf_err < 0.05 * shift_cf
    assert Zb[:, -1, 7:10].mean(axis=0) == pytest.approx(b, abs=1e-3)


@pytest.mark.slow
def test_generated_c_equals_the_vm(tmp_path):
    F = est.function("ekf")
    cg = ca.CodeGenerator("ekf.c", {"with_header": True})
    cg.add(F)
    cg.generate(str(tmp_path) + "/")
    so = tmp_path / "ekf.so"
    subprocess.run(["gcc", "-std=c99", "-O2", "-fPIC", "-shared", str(tmp_path / "ekf.c"),
                    "-o", str(so), "-lm"], check=True, timeout=300)
    C = ca.external(F.name(), str(so))
    t, X, U, XDE = tr.truth(0.2)
    meas = tr.sensors(t, X, XDE, 1, seed=3)
    z = np.asarray(est.init_function("ekf")(meas[0, 0], X[0, :3], Q)).ravel()
    for k in range(len(t)):
        u = U[k - 1] if k else np.zeros(2)
        zv, yv = (np.asarray(v).ravel() for v in F(z, meas[0, k], u, Q))
        zc, yc = (np.asarray(v).ravel() for v in C(z, meas[0, k], u, Q))
        assert np.max(np.abs(zv - zc)) <= 1e-12 * max(1.0, np.abs(zv).max())
        assert np.max(np.abs(yv - yc)) <= 1e-12
        z = zv


def test_scenario_toml_round_trip_and_q():
    """[estimator] kind = "ekf" through the TOML reader (wipcas.io.config finds Ekf's
    fields) and the scenario's q (Ekf.param_vector_for: [sensors], the nominal vehicle)."""
    import dataclasses
    import tomllib

    from wipcas.io import config
    from wipcas.model.sensors import Sensors
    from wipcas.sim.scenario import FIRMWARE_DT, Scenario

    sens = Sensors(imu_rate_hz=1000.0, imu_height=tr.H, gyro_noise=None,
                   gyro_noise_density=2e-4, accel_noise=tr.ACCEL_STD, accel_noise_density=None,
                   gyro_bias=(0.0, 0.02, 0.0), gyro_bias_walk=1e-4, accel_bias=(0.0, 0.0, 0.0),
                   gyro_range=35.0, accel_range=160.0, encoder_cpr=4096,
                   encoder_rate_hz=1000.0, seed=11)
    sc = dataclasses.replace(Scenario.paper("corrected"), sensors=sens, estimator=EKF)
    text = config.scenario_to_toml(sc)
    assert config.scenario_from_dict(tomllib.loads(text)) == sc
    q = dict(zip(ekf.EKF_PARAMS, sc.estimator_params()))
    assert q["dt"] == FIRMWARE_DT and q["cpr"] == 4096 and q["h"] == tr.H
    assert q["gyro_var"] == pytest.approx(2e-4 ** 2 * 1000)
    assert q["bias_walk"] == pytest.approx(1e-8) and q["init_bias"] == pytest.approx(0.02 ** 2)
    assert [q[f"p_{n}"] for n in ("r", "d")] == [sc.controller.nominal.r, sc.controller.nominal.d]
    data = tomllib.loads(text)
    del data["estimator"]["pitch_process_std"]
    with pytest.raises(Exception, match=r"\[estimator\].pitch_process_std.*required"):
        config.scenario_from_dict(data)
