"""Issue 16, firmware side: wip_step_sensors (raw IMU, encoder counters, v_bat -> estimator ->
controller -> inverse motor model) in the generated C, and the SIL sensor loop in C
(wip_sil_run_sensors) against the Python model loop (wipcas.sim.sampled._run_sensor_loop
with ModelImplementation).  docs/firmware-sensors.md."""
from __future__ import annotations

import math
import shutil
from dataclasses import replace

import numpy as np
import pytest

import wipcas.cgen.sil  # noqa: F401  (registers the kit writer)
from wipcas.cgen import sensing
from wipcas.cgen.config import firmware_config
from wipcas.control.estimator import Complementary
from wipcas.model.motors import MotorParams
from wipcas.model.sensors import Sensors
from wipcas.sim import sampled
from wipcas.sim.scenario import Scenario

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")

#: status codes of wip_firmware.h
OK, NONFINITE, SATURATED, DEAD, JUMP, VBAT = 0, 11, 12, 13, 14, 15
CPR = 60000


def _sensors(**kw):
    base = dict(imu_rate_hz=1000.0, imu_height=0.5, gyro_noise=4e-3, gyro_noise_density=None,
                accel_noise=0.04, accel_noise_density=None, gyro_bias=(1e-4, -1.5e-4, 5e-5),
                gyro_bias_walk=1e-5, accel_bias=(0.01, -0.01, 0.015), gyro_range=34.9,
                accel_range=392.0, encoder_cpr=CPR, encoder_rate_hz=1000.0, seed=1)
    base.update(kw)
    return Sensors(**base)


MOTOR = MotorParams(R=0.25, k_t=0.083, N=30.0, eta=0.9, V_bat=24.0, i_max=50.0, b=0.05,
                    tau_c=0.5, w_c=0.5)


def scenario(motors=True, t_end=1.0, actuation="wheel", delay=1):
    """The paper scenario with an IMU, encoders, the complementary filter and (optionally)
    DC motors: the trajectory of the checks."""
    sc = Scenario.paper("corrected", actuation=actuation)
    return replace(sc, controller=replace(sc.controller, torque_limit=100.0),
                   sim=replace(sc.sim, t_end=t_end), sensors=_sensors(),
                   estimator=Complementary(0.03), motors=MOTOR if motors else None,
                   delay_samples=delay if motors else 0)


def _runs(sc, precision):
    lp = sampled._loop(sc)
    fw = sampled.FirmwareImplementation(sc, precision=precision)
    assert fw.reset() == 0
    rf = fw.run_sensors(lp)
    m = sampled.ModelImplementation(sc)
    m.reset()
    rm = sampled._run_sensor_loop(sc, m, lp)
    return fw, rf, rm


@pytest.mark.slow
@pytest.mark.parametrize("motors,actuation", [(True, "wheel"), (False, "wheel"), (True, "body"),
                                              ("inductance", "wheel")])
def test_double_firmware_loop_equals_model_loop_bit_for_bit(motors, actuation):
    sc = scenario(motors=bool(motors), actuation=actuation)
    if motors == "inductance":                      # tau_e = L / R = 8 ms: the lag in C
        sc = replace(sc, motors=replace(sc.motors, L=2e-3))
    _, rf, rm = _runs(sc, "double")
    assert rf.stop == rm.stop and rf.k_end == rm.k_end and rf.n_events == rm.n_events == 0
    for a, b in ((rf.X, rm.X), (rf.TAU, rm.TAU), (rf.A, rm.A)):
        assert np.array_equal(a, b)
    for key in ("SENS", "YHAT", "TAUCMD", "TAUM", "CUR"):
        assert np.array_equal(rf.extra[key], rm.extra[key]), key
    assert rf.extra["peak_current"] == rm.extra["peak_current"]
    assert np.any(rf.TAU != 0) and np.all(np.isfinite(rf.extra["YHAT"]))


#: the float32 bound (docs/firmware-sensors.md: measured at most 8.2e-6 rad and 0.013 in duty
#: over 5 s of the wheel and body runs)
F32_THETA, F32_DUTY = 1e-3, 2e-2


@pytest.mark.slow
def test_float_firmware_within_stated_bound():
    sc = scenario(motors=True, t_end=2.0)
    _, rf, rm = _runs(sc, "single")
    assert rf.stop == rm.stop and rf.n_events == 0
    d_theta = np.max(np.abs(rf.X[:, 3] - rm.X[:, 3]))
    d_duty = np.max(np.abs(rf.TAU - rm.TAU))
    assert 0 < d_theta < F32_THETA and 0 < d_duty < F32_DUTY, (d_theta, d_duty)


@pytest.fixture(scope="module", params=["double", "single"])
def fw(request):
    sc = scenario(motors=True)
    f = sampled.FirmwareImplementation(sc, precision=request.param)
    return f


def _raw(gyro=(0.0, 0.01, 0.0), accel=(0.3, 0.0, 9.81), enc=(0, 0), v_bat=24.0):
    return sampled.RawSensors(np.array(gyro, float), np.array(accel, float),
                              np.array(enc, dtype=np.int64), v_bat)


REF = np.zeros(7)


def test_good_samples_and_encoder_wrap(fw):
    assert fw.reset() == 0
    assert np.all(np.isnan(fw.estimate()))             # no estimate before a sample
    top = 2**31 - 3                                    # the int32 counter wraps in between
    cmd, st = fw.step_sensors(0.0, _raw(enc=(top, top)), REF)
    assert st == OK and np.all(np.abs(cmd) <= 1) and np.any(cmd != 0)
    cmd, st = fw.step_sensors(0.001, _raw(enc=(top + 10, top + 10)), REF)
    assert st == OK
    # 10 counts in 1 ms on both wheels: v_hat = r * 2 pi * 10 / cpr / dt
    v = fw.estimate()[4]
    assert v == pytest.approx(0.5 * 2 * math.pi * 10 / CPR / 1e-3, rel=1e-5)


@pytest.mark.parametrize("raw,want", [
    (dict(gyro=(math.nan, 0, 0)), NONFINITE), (dict(accel=(0, math.inf, 9.8)), NONFINITE),
    (dict(v_bat=math.nan), NONFINITE),
    (dict(accel=(392.0, 0, 9.8)), SATURATED), (dict(gyro=(0, -34.9, 0)), SATURATED),
    (dict(gyro=(0, 0, 0), accel=(0, 0, 0)), DEAD), (dict(accel=(0.5, 0.5, 1.0)), DEAD),
    (dict(enc=(CPR // 4 + 1, 0)), JUMP), (dict(enc=(0, -CPR // 2)), JUMP),
    (dict(v_bat=11.9), VBAT), (dict(v_bat=2e6), VBAT),
])
def test_bad_sensor_input_gives_status_and_zero_duty(fw, raw, want):
    assert fw.reset() == 0
    _, st = fw.step_sensors(0.0, _raw(), REF)
    assert st == OK
    before = fw.estimate()
    cmd, st = fw.step_sensors(0.001, _raw(**raw), REF)
    assert st == want and np.all(cmd == 0), fw.status_name(st)
    assert fw.status_name(st).startswith("WIP_ERR_")
    assert np.array_equal(fw.estimate(), before)     # refused before the estimator
    # the next good sample is accepted (after a jump: counting from the jumped reading)
    enc = raw.get("enc", (0, 0)) if want == JUMP else (0, 0)
    _, st = fw.step_sensors(0.002, _raw(enc=enc), REF)
    assert st == OK


def test_sensor_config_fields_named_and_checked():
    sc = scenario(motors=True)
    spec = sensing.spec_of(sc)
    cfg = firmware_config(sc)
    names = [f.name for f in sensing.sensor_fields(spec)]
    assert names[:4] == ["gyro_range", "accel_range", "encoder_cpr", "estimator.f_c"]
    assert "motors.k_t" in names and names[-1] == "v_bat_min" and "motors.V_bat" not in names
    assert cfg.sens[2] == CPR and cfg.sens[-1] == 12.0
    f = sampled.FirmwareImplementation(sc, precision="single")
    base = f.values.copy()
    k = len(base) - len(cfg.sens)
    for i, bad in ((2, 0.0), (3, 600.0), (names.index("motors.eta"), 1.5), (1, math.nan)):
        f.values = base.copy()
        f.values[k + i] = bad
        assert f.reset() == 8 and f.bad_field == names[i]   # WIP_ERR_CONFIG, by name
    f.values = base
    assert f.reset() == 0
    with pytest.raises(ValueError, match="estimator.crossover_hz|estimator.f_c"):
        firmware_config(replace(sc, estimator=Complementary(600.0)))


@pytest.mark.slow
@pytest.mark.parametrize("single", [1, 0])
def test_sensor_kit_compiles_warning_free(compile_kit, single):
    r = compile_kit(wipcas.cgen.sil.firmware_kit(scenario(motors=True)), single)
    assert r.returncode == 0, r.stderr[-3000:]


def test_sensor_kit_is_the_same_for_every_run_of_a_study():
    """Sensor errors, seeds and the true motor are run-time inputs: one library per study."""
    a = scenario(motors=True)
    b = replace(a, sensors=replace(a.sensors, seed=7, gyro_bias=(3e-4, 0.0, -1e-4)),
                motors=replace(MOTOR, R=0.3, k_t=0.09), controller_motors=MOTOR)
    assert wipcas.cgen.sil.firmware_kit(a) == wipcas.cgen.sil.firmware_kit(b)
    c = replace(a, motors=None, delay_samples=0)
    assert wipcas.cgen.sil.firmware_kit(a) != wipcas.cgen.sil.firmware_kit(c)


EKF = dict(accel_process_std=0.05, yaw_process_std=0.05, pitch_process_std=0.2,
           init_tilt_std=0.05, init_speed_std=0.1, init_rate_std=0.05, gyro_bias_std=0.02)


@pytest.mark.slow
def test_ekf_firmware_loop_equals_model_loop():
    """kind = "ekf" in wip_step_sensors: double bit for bit with the model loop, float32
    within the complementary filter's bound.  (Its init once returned a sparse z0: the C
    wrote 24 packed nonzeros where the firmware reads 90 dense entries, and the loop fell.)"""
    from wipcas.control.estimator import Ekf
    sc = replace(scenario(motors=False), estimator=Ekf(**EKF))
    _, rf, rm = _runs(sc, "double")
    assert rf.stop == rm.stop and rf.k_end == rm.k_end == 1000
    assert np.array_equal(rf.X, rm.X) and np.array_equal(rf.extra["YHAT"], rm.extra["YHAT"])
    _, rs, _ = _runs(sc, "single")
    assert rs.stop == rm.stop
    assert 0 < np.max(np.abs(rs.X[:, 3] - rm.X[:, 3])) < F32_THETA


@pytest.mark.parametrize("kind", ["complementary", "ekf"])
@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_estimator_functions_are_dense(kind, actuation):
    """The generated C of a sparse output writes its nonzeros packed; the firmware indexes
    z densely, so every estimator Function is dense, and generate_c refuses one that is not."""
    import casadi as ca
    from wipcas.cgen import c_precision
    from wipcas.control import estimator as est
    for f in (est.function(kind, actuation), est.init_function(kind, actuation)):
        assert all(f.nnz_out(i) == f.numel_out(i) for i in range(f.n_out())), f.name()
        assert all(f.nnz_in(i) == f.numel_in(i) for i in range(f.n_in())), f.name()
    a = ca.SX.sym("a", 2)
    sparse = ca.Function("wip_sparse", [a], [ca.vertcat(a[0], ca.SX(1, 1))], ["a"], ["b"])
    with pytest.raises(ValueError, match=r"wip_sparse: output 0 \('b'\) is sparse \(1 of 2"):
        c_precision.generate_c(sparse, "wip_sparse", "/nonexistent-not-written")


def test_wall_clock_budget_ends_the_c_sensor_loop_as_its_python_twin():
    """[sim] max_wall_s inside wip_sil_run_sensors: a budget no run can meet stops the C
    loop after the first clock check (CLOCK_EVERY samples), as the Python loop with the
    same firmware stops, with the same rows."""
    from wipcas.sim.outcome import Stop
    sc = scenario(motors=True)
    sc = replace(sc, sim=replace(sc.sim, max_wall_s=1e-6))
    lp = sampled._loop(sc)
    fw = sampled.FirmwareImplementation(sc, precision="double")
    assert fw.reset() == 0
    rc = fw.run_sensors(lp)
    assert fw.reset() == 0
    rp = sampled._run_sensor_loop(sc, fw, lp)
    assert rc.stop is rp.stop is Stop.BUDGET
    assert rc.k_end == rp.k_end == sampled.CLOCK_EVERY
    assert np.array_equal(rc.X, rp.X) and len(rc.X) == sampled.CLOCK_EVERY // lp.m + 1
