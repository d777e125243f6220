"""Issue 16: sensors, estimator and motors in the sampled-data loop (docs/sensors-in-the-loop.md).

``[sensors]``, ``[estimator]``, ``[motors]`` in a Scenario and in TOML; the error streams
(wipcas.sim.sensing); the loop of wipcas.sim.sampled (Python twin and compiled fast twin);
the gyro bias's steady tilt error in closed loop; the Monte Carlo ``vary`` over motors.* and
sensors.*; the two shipped vehicles settle.
"""
from __future__ import annotations

import math
import shutil
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from wipcas.control.estimator import Complementary
from wipcas.io.config import ConfigError, load_scenario, scenario_from_dict, scenario_to_toml
from wipcas.model.motors import MotorParams
from wipcas.model.sensors import Sensors
from wipcas.sim import sampled, sensing
from wipcas.sim.run import simulate
from wipcas.sim.scenario import FIRMWARE_DT, Scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_sensors.toml"
SMALL = ROOT / "scenarios" / "small_robot_sensors.toml"
HAVE_CC = shutil.which("gcc") is not None or shutil.which("cc") is not None

CLEAN = dict(imu_rate_hz=1000.0, imu_height=0.15, gyro_noise=0.0, gyro_noise_density=None,
             accel_noise=0.0, accel_noise_density=None, gyro_bias=(0.0, 0.0, 0.0),
             gyro_bias_walk=0.0, accel_bias=(0.0, 0.0, 0.0), gyro_range=1e3, accel_range=1e3,
             encoder_cpr=2**20, encoder_rate_hz=1000.0, seed=3)


def _small(**changes) -> Scenario:
    return replace(load_scenario(SMALL), montecarlo=None, **changes)


# ------------------------------------------------------------------ the sections
def test_sensors_need_exactly_one_of_each_noise_pair():
    with pytest.raises(ValueError, match=r"sensors.gyro_noise = 0.1, sensors.gyro_noise_density"
                                         r" = 0.001: give exactly one"):
        Sensors(**{**CLEAN, "gyro_noise": 0.1, "gyro_noise_density": 0.001})
    with pytest.raises(ValueError, match="accel_noise = None.*exactly one"):
        Sensors(**{**CLEAN, "accel_noise": None})
    s = Sensors(**{**CLEAN, "gyro_noise": None, "gyro_noise_density": 1e-4})
    assert s.gyro_std == pytest.approx(1e-4 * math.sqrt(1000.0))


@pytest.mark.parametrize("field,value,words", [
    ("imu_rate_hz", 0.0, "sensors.imu_rate_hz = 0.0: must be a finite number > 0"),
    ("gyro_bias", (0.0, 1.0), r"sensors.gyro_bias = \(0.0, 1.0\): must be 3 numbers"),
    ("encoder_cpr", 2.5, "sensors.encoder_cpr = 2.5: must be an integer"),
    ("gyro_bias_walk", -1.0, "sensors.gyro_bias_walk = -1.0: must be a finite number >= 0"),
    ("accel_bias", (0.0, float("nan"), 0.0), r"sensors.accel_bias\[1\] = nan"),
])
def test_sensors_fields_are_validated_by_name(field, value, words):
    with pytest.raises(ValueError, match=words):
        Sensors(**{**CLEAN, field: value})


def test_scenario_rules_for_the_sections():
    base = Scenario.paper()
    sens = Sensors(**CLEAN)
    with pytest.raises(ValueError, match=r"\[estimator\]: required with \[sensors\]"):
        replace(base, sensors=sens)
    with pytest.raises(ValueError, match=r"\[estimator\]: not allowed without \[sensors\]"):
        replace(base, estimator=Complementary(0.5))
    with pytest.raises(ValueError, match="sensors.imu_rate_hz = 300: its period must be a whole"):
        replace(base, sensors=replace(sens, imu_rate_hz=300.0), estimator=Complementary(0.5))
    with pytest.raises(ValueError, match="crossover_hz = 600: must be below half the sample"):
        replace(base, sensors=sens, estimator=Complementary(600.0))
    mot = load_scenario(SMALL).motors
    with pytest.raises(ValueError, match="motors.delay_samples = 2: must be 0 or 1"):
        replace(base, motors=mot, delay_samples=2)
    with pytest.raises(ValueError, match=r"\[controller.motors\]: not allowed without \[motors\]"):
        replace(base, controller_motors=mot)
    sc = replace(base, sensors=sens, estimator=Complementary(0.5))
    assert sc.sampled and not base.sampled
    with pytest.raises(ValueError, match=r"\[noise\]: not allowed with \[sensors\]"):
        replace(sc, noise=replace(sc.noise, theta=0.01))


@pytest.mark.parametrize("path", [PAPER, SMALL])
def test_shipped_sensor_scenarios_round_trip(path):
    sc = load_scenario(path)
    assert sc.sensors is not None and sc.motors is not None and sc.estimator is not None
    back = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)))
    assert back == sc


def test_controller_motors_round_trip_and_default_to_the_true_motors():
    sc = _small()
    assert sc.controller_motors is None and sc.believed_motors == sc.motors
    mine = replace(sc, controller_motors=replace(sc.motors, R=2.0))
    back = scenario_from_dict(tomllib.loads(scenario_to_toml(mine)))
    assert back == mine and back.believed_motors.R == 2.0 and back.motors.R == 2.2


def _toml_with(edit) -> dict:
    d = tomllib.loads(SMALL.read_text())
    d.pop("montecarlo")
    edit(d)
    return d


@pytest.mark.parametrize("edit,words", [
    (lambda d: d.pop("estimator"), r"\[estimator\]: required with \[sensors\]"),
    (lambda d: d["motors"].pop("delay_samples"), r"\[motors\].delay_samples = \(missing\): required"),
    (lambda d: d["motors"].pop("k_t"), r"\[motors\].k_t = \(missing\): required"),
    (lambda d: d["motors"].update(R=-1.0), r"\[motors\].R = -1.0: must be a finite number > 0"),
    (lambda d: d["sensors"].pop("gyro_noise_density"), r"\[sensors\].gyro_noise = "
                                                       r"\(missing\): give gyro_noise or "
                                                       r"gyro_noise_density \(exactly one\)"),
    (lambda d: d["sensors"].update(gyro_noise=0.1), r"give exactly one"),
    (lambda d: d["sensors"].update(speed=1), r"\[sensors\].speed = 1: unknown key"),
    (lambda d: d["sensors"].update(gyro_bias=[0.0, 1.0]), r"\[sensors\].gyro_bias = \[0.0, 1.0\]: "
                                                          r"must be 3 numbers"),
    (lambda d: d["estimator"].update(kind="kalman"), r"\[estimator\].kind = \"kalman\": must be one"),
    (lambda d: d["estimator"].pop("crossover_hz"), r"\[estimator\].crossover_hz = \(missing\): "
                                                   r"required for kind = 'complementary'"),
    (lambda d: d["controller"].update(motors={"Q": 1.0}), r"\[controller.motors\].Q = 1.0: unknown"),
])
def test_bad_sections_are_one_line_config_errors(edit, words):
    with pytest.raises(ConfigError, match=words) as err:
        scenario_from_dict(_toml_with(edit), source="x.toml")
    assert "\n" not in str(err.value) and str(err.value).startswith("x.toml")


# ------------------------------------------------------------------ error streams
def test_streams_follow_the_documented_draw_order():
    s = Sensors(**{**CLEAN, "gyro_noise": 0.01, "accel_noise": 0.2, "gyro_bias": (0.1, 0.2, 0.3),
                   "accel_bias": (-1.0, 0.0, 1.0), "gyro_bias_walk": 0.05, "imu_rate_hz": 500.0})
    n = 1000
    st = sensing.streams(s, n, FIRMWARE_DT)
    assert st.imu_per == 2 and st.gyro_err.shape == (n // 2 + 1, 3)
    rng = np.random.Generator(np.random.PCG64(3))
    zg, za, zw = (rng.standard_normal((n // 2 + 1, 3)) for _ in range(3))
    walk = np.vstack([np.zeros(3), np.cumsum(0.05 * math.sqrt(2e-3) * zw[:-1], axis=0)])
    np.testing.assert_array_equal(st.accel_err, np.array([-1.0, 0.0, 1.0]) + 0.2 * za)
    np.testing.assert_allclose(st.gyro_err, np.array([0.1, 0.2, 0.3]) + walk + 0.01 * zg,
                               rtol=0, atol=1e-15)
    again = sensing.streams(s, n, FIRMWARE_DT)
    assert np.array_equal(again.gyro_err, st.gyro_err)
    other = sensing.streams(replace(s, seed=4), n, FIRMWARE_DT)
    assert not np.array_equal(other.gyro_err, st.gyro_err)


def test_readings_saturate_and_encoders_floor():
    st = sensing.streams(Sensors(**{**CLEAN, "gyro_range": 2.0, "accel_range": 5.0}), 10, 1e-3)
    g, a = sensing.imu_reading(st, 0, [3.0, -3.0, 1.0], [0.0, -9.0, 9.81])
    assert list(g) == [2.0, -2.0, 1.0] and list(a) == [0.0, -5.0, 5.0]
    c = sensing.encoder_counts([2 * math.pi * 1.00001, -1e-9], 100)
    assert c.dtype == np.int64 and list(c) == [100, -1]


# ------------------------------------------------------------------ the loop
def test_python_loop_feeds_the_estimate_and_records_the_sensors():
    sc = _small(sim=replace(_small().sim, t_end=0.05, dt_out=0.01),
                sensors=Sensors(**{**CLEAN, "encoder_cpr": 1920}))
    r = sampled.simulate_sampled(sc, python_loop=True, diagnostics=False)
    c = r.columns
    for name in ("gyro_y", "accel_z", "enc_l", "theta_hat", "err_theta", "duty_l", "i_l",
                 "tau_l", "tau_cmd_l"):
        assert len(c[name]) == len(c["t"])
    # exact sensors: theta_dot_hat is the gyro's pitch rate = theta_dot
    np.testing.assert_allclose(c["theta_dot_hat"], c["theta_dot"], atol=1e-12)
    # encoders: counts are integers, floor of the wheel angle relative to the body
    assert np.all(c["enc_l"] == np.floor(c["enc_l"]))
    assert np.all(np.abs(c["duty_l"]) <= 1.0)
    m = r.metrics
    assert m["peak_current_A"] >= np.max(np.abs(c["i_l"])) and m["peak_current_A"] <= 3.0
    assert m["max_abs_err_theta"] == pytest.approx(np.max(np.abs(c["err_theta"])))


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
@pytest.mark.parametrize("which", ["small_sensors_motors", "paper_sensors_delay0", "small_motors_only",
                                   "small_inductance"])
def test_fast_twin_equals_the_python_loop(which):
    if which == "small_sensors_motors":
        sc = _small()
    elif which == "small_inductance":                  # tau_e = L / R = 1 ms: the lag
        sc = _small()
        sc = replace(sc, motors=replace(sc.motors, L=2.2e-3))
    elif which == "paper_sensors_delay0":
        base = load_scenario(PAPER)
        sc = replace(base, montecarlo=None, motors=None, delay_samples=0)
    else:
        sc = _small(sensors=None, estimator=None)
        sc = replace(sc, noise=replace(sc.noise, theta=0.002, theta_dot=0.01, rate_hz=100.0))
    sc = replace(sc, sim=replace(sc.sim, t_end=0.6))
    py = sampled.simulate_sampled(sc, python_loop=True)
    fast = sampled.simulate_sampled(sc)
    assert py.columns.keys() == fast.columns.keys()
    for k, v in py.columns.items():
        np.testing.assert_allclose(fast.columns[k], v, rtol=0, atol=1e-9, err_msg=k)
    for k in ("peak_current_A", "max_abs_err_theta", "n_saturated", "outcome"):
        assert py.metrics.get(k) == pytest.approx(fast.metrics.get(k), abs=1e-9) \
            if isinstance(py.metrics.get(k), float) else py.metrics.get(k) == fast.metrics.get(k)


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_the_electrical_lag_is_felt_and_vanishes_with_the_inductance():
    """[motors] L (the true motor's): the lagged current changes the run by more than
    rounding; L -> 0 gives the quasi-static run back, and L = 0 is it exactly."""
    sc = _small()
    sc = replace(sc, sim=replace(sc.sim, t_end=0.5))
    runs = {L: sampled.simulate_sampled(replace(sc, motors=replace(sc.motors, L=L)),
                                        diagnostics=False)
            for L in (None, 0.0, 1e-9, 2.2e-3, 2.2e-2)}
    th = {L: r.columns["theta"] for L, r in runs.items()}
    assert np.array_equal(th[0.0], th[None])
    d = {L: float(np.max(np.abs(th[L] - th[None]))) for L in (1e-9, 2.2e-3, 2.2e-2)}
    assert d[1e-9] < 1e-7 < d[2.2e-3] < d[2.2e-2], d
    assert runs[2.2e-2].metrics["outcome"] == runs[None].metrics["outcome"]


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_fast_twin_stops_at_a_fall_like_the_python_loop():
    sc = _small(initial=replace(_small().initial, theta=1.2))
    sc = replace(sc, sim=replace(sc.sim, t_end=1.0))
    py = sampled.simulate_sampled(sc, python_loop=True, diagnostics=False)
    fast = sampled.simulate_sampled(sc, diagnostics=False)
    assert py.metrics["outcome"] == fast.metrics["outcome"] == "fell"
    assert py.t_fall == fast.t_fall
    np.testing.assert_allclose(fast.columns["theta"], py.columns["theta"], atol=1e-9)


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_simulate_dispatches_sensor_scenarios_to_the_sampled_loop():
    sc = _small(sim=replace(_small().sim, t_end=0.5))
    r = simulate(sc)
    assert isinstance(r, sampled.SampledResult) and "theta_hat" in r.columns


# ------------------------------------------------------------------ gyro bias
@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_gyro_bias_leaves_the_complementary_filters_steady_tilt_error_in_closed_loop():
    """b / (2 pi f_c) (docs/sensors.md), reproduced with the controller in the loop: at a
    constant speed upright the accelerometer sees gravity only, and the estimate settles
    b / omega_c above the truth."""
    fc, b = 0.5, 0.02
    from wipcas.control.trajectory import make_trajectory
    base = _small(estimator=Complementary(fc), initial=replace(_small().initial, theta=0.05))
    still = make_trajectory("line", speed=0.3, heading=0.0)      # constant speed: no acceleration
    base = replace(base, trajectory=still, sim=replace(base.sim, t_end=16.0))
    errs = {}
    for bias in (0.0, b, -b):
        sc = replace(base, sensors=Sensors(**{**CLEAN, "gyro_bias": (0.0, bias, 0.0)}))
        r = simulate(sc)
        c = r.columns
        assert r.metrics["outcome"] in ("settled", "completed")
        late = c["t"] >= 12.0
        errs[bias] = float(np.mean(c["err_theta"][late]))
        assert np.ptp(c["err_theta"][late]) < 2e-4          # steady
        assert abs(np.mean(c["theta"][late])) < 5e-3       # the true tilt stays upright
    expected = b / (2 * math.pi * fc)                      # 6.37e-3 rad
    assert abs(errs[0.0]) < 2e-4
    assert errs[b] - errs[0.0] == pytest.approx(expected, rel=0.03)
    assert errs[-b] - errs[0.0] == pytest.approx(-expected, rel=0.03)


# ------------------------------------------------------------------ the two vehicles
@pytest.mark.slow
@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
@pytest.mark.parametrize("path,limit", [(SMALL, 10.0), (PAPER, 60.0)])
def test_both_vehicles_settle_with_sensors_estimator_and_motors(path, limit):
    r = simulate(replace(load_scenario(path), montecarlo=None))
    m = r.metrics
    assert m["outcome"] == "settled" and m["settle_time_s"] < limit
    sc = r.scenario
    assert m["peak_current_A"] <= sc.motors.i_max + 1e-12
    assert m["max_abs_err_theta"] < 0.15


# ------------------------------------------------------------------ Monte Carlo vary
def test_montecarlo_varies_the_true_motors_and_the_sensors_only():
    from wipcas.studies.sampling import apply_point, intervals, sample_point
    base = load_scenario(SMALL)
    spec = base.montecarlo
    assert "motors.R" in spec.names and "sensors.gyro_bias_y" in spec.names
    iv = intervals(spec, base)
    assert iv["motors.R"] == pytest.approx((2.2 * 0.8, 2.2 * 1.2))
    assert iv["sensors.gyro_bias_y"] == (-0.005, 0.005)
    p0, p1 = sample_point(spec, base, 0), sample_point(spec, base, 1)
    s0, s1 = apply_point(base, p0), apply_point(base, p1)
    v = p0.as_dict()
    assert s0.motors.R == v["motors.R"] and s0.sensors.gyro_bias[1] == v["sensors.gyro_bias_y"]
    assert s0.believed_motors == base.motors               # the inverse model keeps its own
    assert s0.sensors.seed == p0.noise_seed != s1.sensors.seed
    assert s0.montecarlo is None and s0.vehicle.m_p == v["m_p"]


def test_montecarlo_vary_errors_name_the_key():
    d = tomllib.loads(SMALL.read_text())
    d["montecarlo"]["vary"]["motors"]["Z"] = 0.2
    with pytest.raises(ConfigError, match=r"\[montecarlo\].vary.motors.Z = 0.2: unknown key"):
        scenario_from_dict(d, source="x.toml")
    d = tomllib.loads(SMALL.read_text())
    d["montecarlo"]["vary"]["sensors"]["gyro_bias_x"] = [0.1, -0.1]
    with pytest.raises(ConfigError, match=r"gyro_bias_x = \[0.1, -0.1\]: must be a range"):
        scenario_from_dict(d, source="x.toml")
    d = tomllib.loads(SMALL.read_text())
    for k in ("sensors", "estimator"):
        d.pop(k)
    d["montecarlo"]["vary"]["sensors"].pop("gyro_bias_x")
    with pytest.raises(ConfigError, match=r"vary.sensors.gyro_bias_y: the scenario has no \[sensors\]"):
        scenario_from_dict(d, source="x.toml")


def test_montecarlo_vary_interval_must_stay_valid():
    d = tomllib.loads(SMALL.read_text())
    d["montecarlo"]["vary"]["motors"]["eta"] = 0.3          # 0.8 * 1.3 > 1
    with pytest.raises(ConfigError, match=r"\[montecarlo\].vary.motors.eta = 0.3: the interval "
                                          r"\[0.56, 1.04\] leaves the valid range \(motors.eta"):
        scenario_from_dict(d, source="x.toml")


def test_the_sensor_loop_honours_the_wall_clock_budget():
    sc = _small(sim=replace(_small().sim, t_end=1.0, max_wall_s=1e-9))
    r = sampled.simulate_sampled(sc, python_loop=True, diagnostics=False)
    assert r.stop is sampled.Stop.BUDGET and r.t[-1] == pytest.approx(0.256)
