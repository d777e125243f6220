"""wipcas identify / experiment (issue 19): logs, identifiability, recovery, intervals, chain."""
from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from wipcas.analysis import experiment as ex
from wipcas.analysis import identify as idf
from wipcas.cli.app import main
from wipcas.io.logs import log_text, read_log
from wipcas.sim.scenario import Scenario

NOISE = {"theta": 0.002, "theta_dot": 0.01, "v": 0.01, "omega": 0.01}
FREE = ("l", "J_c", "J_phi")


@pytest.fixture(autouse=True)
def _cache(monkeypatch, tmp_path_factory):
    if "WIPCAS_CACHE_DIR" not in os.environ:
        monkeypatch.setenv("WIPCAS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def _truth_and_guess():
    sc = Scenario.paper("corrected")
    true = sc.vehicle
    # +-20 % (the guess is what the fit starts from; the truth is what made the log)
    guess = true.replace(l=true.l * 0.8, J_c=true.J_c * 1.2, J_phi=true.J_phi * 1.2)
    return sc, true, guess


def _log(sc, true, duration, columns=("theta", "v", "omega", "theta_dot"), seed=1, **changes):
    esc = ex.experiment_scenario(sc)
    spec = dataclasses.replace(ex.default_spec(true, 3.0, duration_s=duration), **changes)
    spec, run = ex.safe_amplitudes(esc, spec, true)
    cols = run.columns(NOISE, seed)
    return idf.Log(cols["t"], np.column_stack([cols["tau_l"], cols["tau_r"]]),
                   {k: cols[k] for k in columns}, f"sim{duration:g}")


# --------------------------------------------------------------------------- bad logs
GOOD = "t,tau_l,tau_r,theta,theta_dot\n" + "".join(
    f"{0.01 * k!r},0.1,0.1,{0.01 * math.sin(k / 5)!r},0.0\n" for k in range(40))


def _bad(tmp_path, capsys, text, name="log.csv"):
    cfg = tmp_path / "v.toml"
    cfg.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "line"\nspeed = 0.2\n'
                   'heading = 0.0\n[identify]\nfree = ["l"]\n')
    log = tmp_path / name
    if text is not None:
        log.write_text(text)
    code = main(["identify", "--config", str(cfg), "--log", str(log), "--out",
                 str(tmp_path / "out.toml")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out.toml").exists()
    return err


def test_good_log_reads_back_exactly(tmp_path):
    p = tmp_path / "a.csv"
    cols = {"t": np.arange(30) * 0.01, "tau_l": np.linspace(0, 1, 30), "tau_r": np.ones(30),
            "theta": np.linspace(-0.1, 0.1, 30), "v": np.full(30, 0.3)}
    p.write_text(log_text(cols, ["a comment"]))
    lg = read_log(p)
    assert lg.columns == ("theta", "v")
    assert np.array_equal(lg.t, cols["t"]) and np.array_equal(lg.measured["theta"], cols["theta"])
    assert np.array_equal(lg.tau[:, 0], cols["tau_l"])


def test_non_monotone_t(tmp_path, capsys):
    lines = GOOD.splitlines()
    lines[11] = lines[11].replace(lines[11].split(",")[0], "0.05", 1)     # row 11 goes back
    err = _bad(tmp_path, capsys, "\n".join(lines) + "\n")
    assert "column t, row 11" in err and "increase" in err


def test_nan(tmp_path, capsys):
    lines = GOOD.splitlines()
    f = lines[5].split(",")
    f[3] = "nan"
    lines[5] = ",".join(f)
    err = _bad(tmp_path, capsys, "# c\n" + "\n".join(lines) + "\n")
    assert "column theta, row 5 (line 7)" in err and "finite" in err


def test_missing_column(tmp_path, capsys):
    text = "\n".join(",".join(l.split(",")[:4]) for l in GOOD.splitlines()) + "\n"
    text = text.replace("t,tau_l,tau_r,theta", "t,tau_l,tau_r,v", 1)
    err = _bad(tmp_path, capsys, text)
    assert "'theta' is missing" in err


def test_degrees(tmp_path, capsys):
    lines = GOOD.splitlines()
    f = lines[8].split(",")
    f[3] = "12.5"
    lines[8] = ",".join(f)
    err = _bad(tmp_path, capsys, "\n".join(lines) + "\n")
    assert "column theta, row 8" in err and "degrees?" in err


def _bad_raw(tmp_path, capsys, header, identify_extra=""):
    cfg = tmp_path / "v.toml"
    cfg.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "line"\nspeed = 0.2\n'
                   'heading = 0.0\n[identify]\nfree = ["l"]\n' + identify_extra)
    lines = GOOD.splitlines()
    n = len(header.split(","))
    rows = [",".join((l.split(",") + ["0"] * 9)[:n]) for l in lines[1:]]
    (tmp_path / "raw.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    code = main(["identify", "--config", str(cfg), "--log", str(tmp_path / "raw.csv"), "--out",
                 str(tmp_path / "out.toml")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out.toml").exists()
    return err


def test_raw_imu_log_without_imu_height_names_the_field(tmp_path, capsys):
    err = _bad_raw(tmp_path, capsys, "t,tau_l,tau_r,gyro_y,accel_x,accel_z")
    assert "[identify].imu_height is missing" in err and "gyro_y" in err


def test_raw_encoder_log_without_cpr_names_the_field(tmp_path, capsys):
    err = _bad_raw(tmp_path, capsys, "t,tau_l,tau_r,theta,enc_l,enc_r", "imu_height = 0.3\n")
    assert "[identify].encoder_cpr is missing" in err and "enc_l" in err


def test_duty_log_without_motors_names_the_section(tmp_path, capsys):
    err = _bad_raw(tmp_path, capsys, "t,duty_l,duty_r,theta,theta_dot")
    assert "[identify.motors] is missing" in err


MOTORS_TOML = ("[identify.motors]\nR = 1.0\nk_t = 0.05\nN = 50.0\neta = 0.9\nV_bat = 24.0\n"
               "i_max = 20.0\nb = 0.01\ntau_c = 0.05\nw_c = 0.5\n")


def test_sensor_settings_are_read_from_identify_and_checked(tmp_path):
    from wipcas.io.config import ConfigError, load_scenario
    from wipcas.io.idconfig import identify_spec
    cfg = tmp_path / "v.toml"
    head = ('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "line"\nspeed = 0.2\n'
            'heading = 0.0\n[identify]\nfree = ["l", "k_t"]\nimu_height = 0.3\n'
            'encoder_cpr = 4096\n')
    cfg.write_text(head + MOTORS_TOML)
    spec = identify_spec(cfg, load_scenario(cfg, require_gains=False))
    assert spec.imu_height == 0.3 and spec.encoder_cpr == 4096.0
    assert spec.motors.k_t == 0.05 and spec.motors.L is None and spec.free == ("l", "k_t")
    for text, field in ((head + MOTORS_TOML.replace("R = 1.0", "R = -1.0"), "[identify.motors].R"),
                        (head + MOTORS_TOML.replace("w_c = 0.5\n", ""), "[identify.motors].w_c"),
                        (head.replace("4096", "0") + MOTORS_TOML, "[identify].encoder_cpr"),
                        (head + MOTORS_TOML.replace("N = 50.0", "Q = 1.0"), "Q"),
                        (head + MOTORS_TOML + "L = 0.001\n", "[identify.motors].L = 0.001: not allowed"),
                        (head, "[identify].free")):             # k_t free without motors
        cfg.write_text(text)
        with pytest.raises(ConfigError) as e:
            identify_spec(cfg, load_scenario(cfg, require_gains=False))
        assert field in str(e.value) and "\n" not in str(e.value), (field, str(e.value))


def test_motor_constant_free_with_a_torque_log_is_refused():
    lg = idf.Log(np.arange(30) * 0.01, np.zeros((30, 2)),
                 {"theta": np.zeros(30), "v": np.zeros(30)}, "a.csv")
    from wipcas.model.motors import MotorParams
    mp = MotorParams(R=1.0, k_t=0.05, N=50.0, eta=0.9, V_bat=24.0, i_max=20.0, b=0.01,
                     tau_c=0.05, w_c=0.5)
    spec = idf.IdentifySpec(guess=idf.Params.paper(), free=("l", "k_t"), motors=mp)
    with pytest.raises(ValueError, match="only a duty-driven log"):
        idf.check_logs([lg], spec)


def test_raw_columns_in_the_wrong_units_are_refused(tmp_path, capsys):
    lines = GOOD.splitlines()
    rows = [f"{l.split(',')[0]},0.1,0.1,{l.split(',')[3]},{20.5 if k == 6 else 0.0}"
            for k, l in enumerate(lines[1:], start=1)]
    err = _bad(tmp_path, capsys, "t,tau_l,tau_r,theta,enc_l\n" + "\n".join(rows) + "\n")
    assert "column enc_l, row 6" in err and "integer counts" in err
    rows = [f"{l.split(',')[0]},{150.0 if k == 3 else 0.1},0.1,{l.split(',')[3]},0.0"
            for k, l in enumerate(lines[1:], start=1)]
    err = _bad(tmp_path, capsys, "t,duty_l,duty_r,theta,gyro_y\n" + "\n".join(rows) + "\n")
    assert "column duty_l, row 3" in err and "percent?" in err
    err = _bad(tmp_path, capsys, GOOD.replace("theta_dot", "duty_l", 1))
    assert "both" in err or "duty_r" in err


def test_huge_file_is_refused_by_size_before_reading(tmp_path, capsys):
    p = tmp_path / "huge.csv"
    with open(p, "wb") as fh:
        fh.truncate(1 << 30)                 # 1 GB, sparse: reading it would take a while
    err = _bad(tmp_path, capsys, None, "huge.csv")
    assert "1,073,741,824 bytes" in err


# --------------------------------------------------------------------------- identifiability
def test_fisher_analysis_finds_an_exactly_collinear_direction():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(400, 1))
    Jq = np.hstack([a, -a, rng.normal(size=(400, 1))])       # q0 and q1 enter as q0 - q1 only
    prob = SimpleNamespace(S=2, n_free=3, spec=SimpleNamespace(free=("m_p", "l", "J_c")))
    ide = idf.analyse(prob, Jq, [np.zeros((200, 1)), np.zeros((200, 1))])
    assert ide.unidentifiable == [2]
    v = ide.directions[:, 2]
    assert abs(abs(v[0]) - abs(v[1])) < 1e-9 and v[0] * v[1] > 0 and abs(v[2]) < 1e-9
    assert set(ide.not_reported()) == {"m_p", "l"}
    # a start state that explains q2's effect removes its information too
    ide2 = idf.analyse(prob, Jq, [Jq[:200, 2:3], Jq[200:, 2:3]])
    assert len(ide2.unidentifiable) == 2


@pytest.mark.slow
def test_pitch_only_log_is_reported_unidentifiable(tmp_path, capsys):
    sc, true, _ = _truth_and_guess()
    lg = _log(sc, true, 6.0, columns=("theta", "theta_dot"), amp_diff=0.0)
    spec = idf.IdentifySpec(guess=true.replace(m_p=true.m_p * 1.1, l=true.l * 0.9),
                            free=("m_p", "l", "J_c"), max_iter=40)
    r = idf.identify(spec, [lg])
    assert r.prior.unidentifiable and {"l", "J_c"} <= set(r.not_reported)
    rows = {row["name"]: row for row in r.table()}
    for k in r.not_reported:                       # no value reported: the guess is kept
        assert not rows[k]["reported"] and rows[k]["value"] == getattr(spec.guess, k)
    text = " ".join(idf.advice(r.prior, r.problem.columns))
    assert "not identifiable" in text and "log v" in text


# --------------------------------------------------------------------------- recovery
@pytest.mark.slow
def test_perturbed_vehicle_is_recovered_within_its_interval_and_intervals_shrink():
    sc, true, guess = _truth_and_guess()
    spec = idf.IdentifySpec(guess=guess, free=FREE)
    sd = {}
    for T in (10.0, 40.0):
        r = idf.identify(spec, [_log(sc, true, T)])
        assert r.status == "Solve_Succeeded" and not r.not_reported
        for row in r.table():
            t = getattr(true, row["name"])
            assert row["lo"] <= t <= row["hi"], (T, row, t)
            assert abs(row["value"] / t - 1) < 0.05
        sd[T] = {row["name"]: row["rel_sd"] for row in r.table()}
        # the noise the fit estimates is the noise that was added
        for i, c in enumerate(r.problem.columns):
            assert r.sigma[i] == pytest.approx(NOISE[c], rel=0.1)
    ratio = {k: sd[40.0][k] / sd[10.0][k] for k in FREE}
    # 1/sqrt(4) = 0.5 for a stationary excitation
    assert 0.35 < ratio["J_phi"] < 0.65, ratio
    assert all(x < 0.9 for x in ratio.values()), ratio


# --------------------------------------------------------------------------- the chain
@pytest.mark.slow
def test_chain_experiment_log_identify_tune_mc_codegen(tmp_path, capsys):
    base = ('[trajectory]\nkind = "circle"\nradius = 2.0\nomega = 0.5\n')
    guess = tmp_path / "vehicle.toml"
    guess.write_text('name = "mine"\n[vehicle]\npreset = "paper"\nactuation = "wheel"\nl = 0.8\nJ_c = 0.75\n'
                     'J_phi = 1.8\n[controller]\ngains = "defaults"\n' + base +
                     '[identify]\nfree = ["l", "J_c", "J_phi"]\n')
    truth = tmp_path / "truth.toml"                  # hidden from the fit: only the log sees it
    truth.write_text('[vehicle]\npreset = "paper"\n' + base)
    exp, log = tmp_path / "exp.toml", tmp_path / "log.csv"
    assert main(["experiment", "--config", str(guess), "--out", str(exp), "--log", str(log),
                 "--true", str(truth), "--duration", "20"]) == 0
    ident = tmp_path / "ident.toml"
    assert main(["identify", "--config", str(guess), "--log", str(log), "--out", str(ident)]) == 0
    out = capsys.readouterr().out
    data = tomllib.loads(ident.read_text())
    for k, t in (("l", 1.0), ("J_c", 0.625), ("J_phi", 1.5)):
        assert abs(data["vehicle"][k] / t - 1) < 0.1, (k, data["vehicle"][k])
        assert 0 < data["montecarlo"]["vary"][k] < 0.2
    assert (tmp_path / "ident.report" / "identify.md").is_file()
    assert (tmp_path / "ident.report" / "residual_theta.png").is_file()
    assert "95 %" in out
    tuned = tmp_path / "tuned.toml"
    assert main(["tune", "--config", str(ident), "--out", str(tuned)]) == 0
    assert main(["mc", "--config", str(tuned), "--n", "4", "--out", str(tmp_path / "mc")]) == 0
    assert main(["codegen", "--config", str(tuned), "--out", str(tmp_path / "cg"),
                 "--tau-max", "50"]) == 0
    assert (tmp_path / "cg" / "wip_config_mine.c").is_file()


# --------------------------------------------------------------------------- MuJoCo logs
# tests/test_idvalidate.py: the MuJoCo logs of two vehicles, written and identified (make validate)


# --------------------------------------------------------------------------- fast path vs slow
@pytest.mark.slow
def test_compiled_segment_and_its_sensitivities_match_the_vm_and_finite_differences():
    from wipcas.model.exported import Actuation, PlantVariant
    from wipcas.model.params import Params
    args = (PlantVariant.DERIVED, Actuation.WHEEL, 2)
    F_vm = idf.interval_function(*args)
    F, *_ = idf.compiled_steps(*args)
    cols = ("theta", "v", "theta_dot")
    fy, fj = idf.segment_functions(*args, 11, cols)
    rng = np.random.default_rng(4)
    x0 = np.array([0.0, 0.0, 0.1, 0.05, 0.3, 0.2, -0.1])
    U = np.vstack([rng.normal(0, 1, (2, 11)), np.full((1, 11), 0.01)])
    p = np.concatenate([Params.paper().as_vector(), [0.3], np.zeros(3)])
    # compiled interval == the virtual machine's
    assert np.allclose(np.asarray(F(x0, U[:, 0], p)), np.asarray(F_vm(x0, U[:, 0], p)),
                       rtol=1e-13, atol=1e-15)
    Jx, Jp = (np.asarray(v) for v in fj(x0, U, p))
    y = lambda x, q: np.asarray(fy(x, U, q)).ravel(order="F")
    for j in range(7):
        e = np.zeros(7); e[j] = 1e-6
        fd = (y(x0 + e, p) - y(x0 - e, p)) / 2e-6
        assert np.allclose(Jx[:, j], fd, atol=1e-6), j
    for j in range(10):
        e = np.zeros(14); e[j] = 1e-6 * p[j]
        fd = (y(x0, p + e) - y(x0, p - e)) / (2 * e[j])
        assert np.allclose(Jp[:, j], fd, atol=1e-5 * max(1.0, np.abs(fd).max())), j


# --------------------------------------------------------------------------- raw sensor columns
IMU_NOISE = {"gyro_x": 0.005, "gyro_y": 0.005, "gyro_z": 0.005,
             "accel_x": 0.05, "accel_y": 0.05, "accel_z": 0.05}
RAW = idf.IMU_COLUMNS + idf.ENCODER_COLUMNS
H, CPR, BIAS = 0.3, 4096, 0.02


def _check_recovered(r, true, names=FREE):
    assert not r.not_reported
    rows = {row["name"]: row for row in r.table()}
    for k in names:
        t = getattr(true, k)
        assert rows[k]["lo"] <= t <= rows[k]["hi"], (rows[k], t)
        assert abs(rows[k]["value"] / t - 1) < 0.05, rows[k]


@pytest.mark.slow
def test_raw_imu_and_encoder_log_without_states_is_recovered_within_the_intervals(tmp_path):
    sc, true, guess = _truth_and_guess()
    esc = ex.experiment_scenario(sc)
    spec, run = ex.safe_amplitudes(esc, ex.default_spec(true, 3.0, duration_s=10.0), true)
    cols = run.raw_columns(true, "wheel", H, CPR, IMU_NOISE, seed=2, bias={"gyro_y": BIAS})
    path = tmp_path / "raw.csv"                 # through the file format: counts as integers
    path.write_text(log_text({k: cols[k] for k in ("t", "tau_l", "tau_r") + RAW}))
    assert ",".join(RAW) in path.read_text().splitlines()[0]
    lg = read_log(path)
    assert lg.columns == RAW and lg.raw
    free = FREE + ("gyro_bias_y",)
    r = idf.identify(idf.IdentifySpec(guess=guess, free=free, imu_height=H, encoder_cpr=CPR), [lg])
    _check_recovered(r, true)
    b = next(row for row in r.table() if row["name"] == "gyro_bias_y")
    assert b["lo"] <= BIAS <= b["hi"] and b["hi"] - b["lo"] < 0.1 * BIAS and b["guess"] == 0.0, b
    # the encoders' noise is their quantisation, the IMU's the noise that was added
    sig = dict(zip(r.problem.columns, r.sigma))
    q = 2 * math.pi / CPR / math.sqrt(12)
    assert sig["enc_l"] == pytest.approx(q, rel=0.05) and sig["enc_r"] == pytest.approx(q, rel=0.05)
    for k, s in IMU_NOISE.items():
        assert sig[k] == pytest.approx(s, rel=0.1), k
    # the command line: [identify] imu_height and encoder_cpr, the report per raw column
    cfg = tmp_path / "v.toml"
    cfg.write_text('[vehicle]\npreset = "paper"\nactuation = "wheel"\n' + "".join(
        f"{k} = {getattr(guess, k)!r}\n" for k in FREE) + '[trajectory]\nkind = "line"\n'
        'speed = 0.2\nheading = 0.0\n[identify]\nfree = ["l", "J_c", "J_phi", "gyro_bias_y"]\n'
        f"imu_height = {H}\nencoder_cpr = {CPR}\n")
    assert main(["identify", "--config", str(cfg), "--log", str(path), "--out",
                 str(tmp_path / "id.toml")]) == 0
    data = tomllib.loads((tmp_path / "id.toml").read_text())
    for row in r.table()[:3]:
        assert data["vehicle"][row["name"]] == pytest.approx(row["value"], rel=1e-9)
    assert "gyro_bias_y" not in data["vehicle"] and "gyro_bias_y" not in data["montecarlo"]["vary"]
    assert (tmp_path / "id.report" / "residual_enc_l.png").is_file()
    assert "`wip_imu` at h = 0.3 m" in (tmp_path / "id.report" / "identify.md").read_text()
    # a wrong IMU height is a wrong model: the fit gets visibly worse
    bad = idf.identify(idf.IdentifySpec(guess=guess, free=free, imu_height=0.6,
                                        encoder_cpr=CPR), [lg])
    assert dict(zip(bad.problem.columns, bad.rms))["accel_x"] > 2 * IMU_NOISE["accel_x"]


def _duty_run(true, mp, duration, seed=5):
    """A duty-driven closed loop written here, independently of the fit's model: the
    experiment's lqr step and multisine give the torque wanted, duty_for turns it into a
    duty at the sample's encoder rate, and RK4 integrates wip_plant under the motor torque
    at the duty held and the encoder rate of each stage; the battery sags with the current."""
    import casadi as ca
    from wipcas.model import exported, motors
    from wipcas.sim.closedloop import initial_state
    from wipcas.sim.discrete import controller_step_function
    sc = Scenario.paper("corrected")
    esc = ex.experiment_scenario(sc)
    spec, _ = ex.safe_amplitudes(esc, ex.default_spec(true, 3.0, duration_s=duration), true)
    ctrl = esc.controller
    Fc = controller_step_function(ctrl.structure)
    plant, enc, imu = exported.plant(), exported.encoders("wheel"), exported.imu()
    p = ca.DM(true.as_vector())
    xs, d, vb = ca.SX.sym("x", 9), ca.SX.sym("d", 2), ca.SX.sym("vb")
    mpv = mp.as_vector().copy()
    mpx = ca.vertcat(*[vb if k == "V_bat" else float(v)
                       for k, v in zip(motors.MOTOR_PARAM_NAMES, mpv)])
    rate = enc(xs[:7], p)
    tau = ca.vertcat(*[motors.torque(d[i], rate[i], mpx) for i in range(2)])
    f = ca.Function("f", [xs, ca.vertcat(d, vb)], [ca.vertcat(plant(xs[:7], tau, p), rate)])
    taus = ca.Function("tau", [xs, ca.vertcat(d, vb)], [tau])
    step = ca.simpleRK(f, 5, 4)
    N = spec.n_samples
    t = np.arange(N) * spec.dt
    exc = ex.multisine(spec, t)
    ref = np.asarray(esc.trajectory.function().map(N)(t.reshape(1, -1)))
    Z0 = initial_state(esc)
    z, a = np.concatenate([Z0[:7], [0.0, 0.0]]), Z0[7:]
    Z, duty, vbat = [], [], []
    for k in range(N):
        tc, a = Fc(z[:7], ref[:, k], a, spec.dt, ctrl.param_vector())
        tw = np.clip(np.asarray(tc).ravel() + exc[k], -ctrl.torque_limit, ctrl.torque_limit)
        w = np.asarray(enc(z[:7], p)).ravel()
        v_bat = mp.V_bat - 0.05 * np.sum(np.abs(tw))            # a sagging battery, V
        dk = np.array([float(motors.duty_for(tw[i], w[i], mp.as_vector())) for i in range(2)])
        Z.append(z)
        duty.append(dk)
        vbat.append(v_bat)
        z = np.asarray(step(z, np.append(dk, v_bat), spec.dt)).ravel()
    Z, duty, vbat = np.array(Z), np.array(duty), np.array(vbat)
    u = np.column_stack([duty, vbat]).T
    tau_k = np.asarray(taus.map(N)(Z.T, u))
    xd = np.asarray(plant.map(N)(Z[:, :7].T, tau_k, p))
    gyro, accel = (np.asarray(v) for v in imu.map(N)(Z[:, :7].T, xd, p, H))
    rng = np.random.default_rng(seed)
    cols = {"t": t, "duty_l": duty[:, 0], "duty_r": duty[:, 1], "v_bat": vbat}
    for i, n in enumerate(idf.IMU_COLUMNS):
        cols[n] = (gyro if i < 3 else accel)[i % 3] + rng.normal(0, IMU_NOISE[n], N)
    for i, n in enumerate(idf.ENCODER_COLUMNS):
        cols[n] = np.floor(Z[:, 7 + i] * CPR / (2 * math.pi))
    return cols


@pytest.mark.slow
def test_duty_log_is_fitted_through_the_motor_model_with_a_free_motor_constant(tmp_path):
    from wipcas.model.motors import MotorParams
    sc, true, guess = _truth_and_guess()
    mp = MotorParams(R=1.0, k_t=0.05, N=50.0, eta=0.9, V_bat=24.0, i_max=20.0, b=0.01,
                     tau_c=0.05, w_c=0.5)
    cols = _duty_run(true, mp, 10.0)
    path = tmp_path / "duty.csv"
    path.write_text(log_text(cols))
    lg = read_log(path)
    assert lg.drive == "duty" and lg.tau is None and lg.columns == RAW
    mp_guess = dataclasses.replace(mp, k_t=mp.k_t * 1.15)
    r = idf.identify(idf.IdentifySpec(guess=guess, free=FREE + ("k_t",), imu_height=H,
                                      encoder_cpr=CPR, motors=mp_guess), [lg])
    _check_recovered(r, true)
    row = next(x for x in r.table() if x["name"] == "k_t")
    assert row["lo"] <= mp.k_t <= row["hi"] and abs(row["value"] / mp.k_t - 1) < 0.05, row
    assert r.motors.k_t == row["value"] and "k_t" not in r.vary()
