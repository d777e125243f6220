"""wipcas.design.tune and `wipcas tune`: the linearisation is the generated plant's, the predicted
poles of the loop as simulated are the requested ones, and a tuned non-paper vehicle settles."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wipcas.model import exported as model
from wipcas.design import tune
from wipcas.cli.app import main
from wipcas.io.config import load_scenario
from wipcas.control.controllers import Controller, Gains
from wipcas.model.params import Params

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = ROOT / "scenarios" / "vehicles"


def vehicle(name: str) -> Params:
    return load_scenario(VEHICLES / f"{name}.toml", require_gains=False).vehicle


def test_the_vehicles_are_consistent_and_an_order_of_magnitude_from_the_paper():
    paper = Params.paper()
    mass = {n: (lambda p: p.m_p + p.m_c + 2 * p.m_w)(vehicle(n)) for n in
            ("heavy_short", "transporter", "desktop")}
    for n in mass:
        assert vehicle(n).consistency_issues() == [], n
    m0 = paper.m_p + paper.m_c + 2 * paper.m_w
    assert mass["transporter"] > 9 * m0 and mass["desktop"] < m0 / 10
    assert vehicle("desktop").l < paper.l / 10 and vehicle("heavy_short").r == paper.r / 5


@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_linearisation_matches_finite_differences_of_the_generated_plant(actuation):
    p = vehicle("heavy_short")
    v = 0.7
    A, B = tune.plant_jacobians(p, v, actuation)
    f = model.plant("derived", actuation)
    x0, u0, h = np.array([0, 0, 0, 0, v, 0, 0.0]), np.zeros(2), 1e-6
    fd_A = np.column_stack([(np.array(f(x0 + h * e, u0, p.as_vector())) - np.array(f(x0 - h * e, u0, p.as_vector()))).ravel() / (2 * h)
                            for e in np.eye(7)])
    fd_B = np.column_stack([(np.array(f(x0, h * e, p.as_vector())) - np.array(f(x0, -h * e, p.as_vector()))).ravel() / (2 * h)
                            for e in np.eye(2)])
    assert np.allclose(A, fd_A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    assert np.allclose(B, fd_B, rtol=1e-6, atol=1e-6 * np.abs(B).max())
    # the subsystem numbers the design uses are entries of that Jacobian (rows v', omega', theta'')
    lin = tune.linearise(p, actuation)
    assert lin.a_theta == pytest.approx(A[6, 3], rel=1e-9)
    assert lin.a_v == pytest.approx(A[4, 3], rel=1e-9)
    assert lin.g_theta == pytest.approx(B[6, 0], rel=1e-9) and lin.g_v == pytest.approx(B[4, 1], rel=1e-9)
    assert lin.g_omega == pytest.approx(B[5, 1], rel=1e-9)


@pytest.mark.parametrize("name", ["heavy_short", "desktop"])
def test_omega0_is_the_unstable_pole_of_the_open_loop(name):
    p = vehicle(name)
    lin = tune.linearise(p)
    A, _ = tune.plant_jacobians(p)
    ev = np.linalg.eigvals(A)
    assert np.max(ev.real) == pytest.approx(lin.omega0, rel=1e-9)
    assert lin.l_eff < p.l          # the base's recoil shortens the equivalent pendulum


@pytest.mark.parametrize("name, spec, actuation", [
    ("heavy_short", tune.PoleSpec(), "wheel"),
    ("heavy_short", tune.PoleSpec(), "body"),
    ("desktop", tune.PoleSpec((3.0, 1.5, 0.8, 0.5, 0.25), yaw=0.7, planner=0.3), "body"),
    ("transporter", tune.PoleSpec((1.5, 1.2, 0.9, 0.6, 0.4), yaw=1.3, planner=0.2), "wheel"),
])
def test_predicted_poles_of_the_simulated_loop_equal_the_requested(name, spec, actuation):
    p = vehicle(name)
    d = tune.design(p, 0.8, spec, actuation=actuation)
    omega0 = d.linearisation.omega0
    assert d.requested["longitudinal"] == pytest.approx(-omega0 * np.array(spec.longitudinal))
    poles = tune.closed_loop_poles(Controller.build("corrected", p, d.gains, actuation=actuation), 0.8)
    assert poles.shape == (9,)
    assert np.max(np.abs(poles - d.requested_all())) < 1e-6 * omega0


@pytest.mark.parametrize("rho", [1e-3, 0.05])
def test_placement_accounts_for_the_regularisation_of_72(rho):
    """(72) scales the law by 1/(1 + rho) at Theta-hat(0): place() includes it exactly (the
    poles match for a large rho too), and ignoring it misses coinciding yaw/planner pairs."""
    p = vehicle("heavy_short")
    lin = tune.linearise(p)
    spec = tune.PoleSpec((2.5, 1.2, 0.7, 0.4, 0.2), yaw=0.6, planner=0.6)   # a quadruple pole
    req = spec.poles(lin.omega0)
    xi2 = tune.fuzzy_xi0_sq(Controller.build("corrected", p).fuzzy)
    want = tune._sorted(np.concatenate(list(req.values())))
    g = tune.place(lin, req, 1.0, xi2, rho=rho)
    assert g.rho == rho
    poles = tune.closed_loop_poles(Controller.build("corrected", p, g), 1.0)
    assert np.max(np.abs(poles - want)) < 1e-3 * lin.omega0     # a 4-fold root: error ~ eps^(1/4)
    ignored = dataclasses.replace(tune.place(lin, req, 1.0, xi2, rho=1e-15), rho=rho)
    poles0 = tune.closed_loop_poles(Controller.build("corrected", p, ignored), 1.0)
    assert np.max(np.abs(poles0 - want)) > 1e-2 * lin.omega0


def test_the_paper_gains_put_the_paper_loop_where_the_linearisation_says():
    """closed_loop_poles of the Section 6 (corrected) gains: all stable, 9 of them."""
    poles = tune.closed_loop_poles(Controller.build("corrected", Params.paper()), 1.0)
    assert poles.shape == (9,) and np.max(poles.real) < 0


@pytest.mark.slow
@pytest.mark.parametrize("actuation", ["wheel", "body"])
def test_tune_heavy_short_writes_gains_that_settle(tmp_path, capsys, actuation):
    cfg = tmp_path / "heavy.toml"
    text = (VEHICLES / "heavy_short.toml").read_text()
    assert 'actuation = "wheel"' in text                      # stated (issue 20, B2)
    cfg.write_text(text.replace('actuation = "wheel"', f'actuation = "{actuation}"', 1))
    out = tmp_path / "tuned.toml"
    assert main(["tune", "--config", str(cfg), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "omega0 = 8.2" in text and "predicted poles" in text and "settled" in text
    sc = load_scenario(out)                                   # every gain explicit: loads
    assert sc.vehicle == vehicle("heavy_short")
    assert sc.actuation.value == actuation and sc.controller.actuation.value == actuation
    assert sc.controller.gains != Gains.corrected()
    assert "gains designed by `wipcas tune" in out.read_text()
    run = tmp_path / "run"
    assert main(["sim", "--config", str(out), "--out", str(run)]) == 0
    assert "settled" in capsys.readouterr().out


def test_untuned_vehicle_is_refused_by_sim(tmp_path, capsys):
    assert main(["sim", "--config", str(VEHICLES / "heavy_short.toml"), "--out", str(tmp_path / "r")]) == 2
    assert "wipcas tune --config" in capsys.readouterr().err


def test_tune_says_so_and_writes_nothing_when_verification_fails(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text((VEHICLES / "transporter.toml").read_text().replace("t_end = 10.0", "t_end = 1.0"))
    out = tmp_path / "tuned.toml"
    code = main(["tune", "--config", str(cfg), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 5 and "verification FAILED" in text and not out.exists()


def test_tune_refuses_the_printed_variant(tmp_path, capsys):
    code = main(["tune", "--config", str(VEHICLES / "desktop.toml"), "--out", str(tmp_path / "t.toml"),
                 "--variant", "printed"])
    err = capsys.readouterr().err
    assert code == 2 and "unstable for every positive gain" in err and "(66)+(67)" in err


@pytest.mark.parametrize("args, key", [(["--poles", "1,2,3"], "longitudinal"),
                                       (["--poles", "1,x,3,4,5"], "--poles"),
                                       (["--yaw", "-1"], "yaw")])
def test_bad_pole_options_are_usage_errors(tmp_path, capsys, args, key):
    code = main(["tune", "--config", str(VEHICLES / "desktop.toml"), "--out", str(tmp_path / "t.toml"), *args])
    assert code == 2 and key in capsys.readouterr().err


def test_tune_lqr_uses_brysons_rule_and_settles(tmp_path, capsys):
    out = tmp_path / "lqr.toml"
    assert main(["tune", "--config", str(VEHICLES / "desktop.toml"), "--out", str(out),
                 "--variant", "lqr"]) == 0
    assert "Bryson" in capsys.readouterr().out
    sc = load_scenario(out)
    g, lin, p = sc.controller.gains, tune.linearise(sc.vehicle, sc.controller.actuation), sc.vehicle
    assert sc.controller.actuation.value == "body"           # desktop.toml states it (issue 20)
    assert sc.controller.variant == "lqr"
    assert g.q_theta == pytest.approx(1 / tune.BRYSON_TILT ** 2)
    # r: the torque that balances gravity at the design tilt, per wheel
    assert g.r == pytest.approx((2 * abs(lin.g_theta) / (lin.a_theta * tune.BRYSON_TILT)) ** 2)
    assert np.max(tune.closed_loop_poles(sc.controller, 0.3).real) < 0


def test_lqr_does_not_take_pole_options(tmp_path, capsys):
    code = main(["tune", "--config", str(VEHICLES / "desktop.toml"), "--out", str(tmp_path / "t.toml"),
                 "--variant", "lqr", "--planner", "0.3"])
    assert code == 2 and "Bryson" in capsys.readouterr().err


def test_out_that_is_a_directory_is_refused_before_any_work(tmp_path, capsys):
    assert main(["tune", "--config", str(VEHICLES / "desktop.toml"), "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "is a directory" in captured.err and "verification" not in captured.out


def test_variant_defaults_to_the_scenarios(tmp_path, capsys):
    cfg = tmp_path / "d.toml"
    cfg.write_text((VEHICLES / "desktop.toml").read_text().replace('variant = "corrected"', 'variant = "lqr"'))
    assert main(["tune", "--config", str(cfg), "--out", str(tmp_path / "t.toml")]) == 0
    assert "variant lqr" in capsys.readouterr().out
    printed = ROOT / "scenarios" / "paper_printed.toml"
    assert main(["tune", "--config", str(printed), "--out", str(tmp_path / "p.toml")]) == 2
    assert "--variant corrected" in capsys.readouterr().err


def test_compare_on_another_vehicle_tunes_the_other_variants_and_says_so():
    from wipcas.analysis import compare
    from wipcas.control.lqr import LqrGains
    base = load_scenario(VEHICLES / "heavy_short.toml", require_gains=False)
    sc = tune.tuned_scenario(base, tune.design_for(base).gains)
    chosen = compare.variant_gains(sc)
    assert chosen["corrected"] == (sc.controller.gains, "the scenario's")
    assert chosen["lqr"][1].startswith("tuned") and chosen["lqr"][0] != LqrGains.defaults()
    assert chosen["lqr"][0] == tune.design_for(sc, variant="lqr").gains
    assert chosen["printed"][0] == Gains.paper() and "cannot be tuned" in chosen["printed"][1]
    md = compare.comparison_markdown(sc, {})
    assert "`lqr` tuned (wipcas tune)" in md


def test_keep_failed_writes_the_failed_gains_to_a_failed_toml(tmp_path, capsys):
    """Issue 20, B10: --keep-failed writes the gains that failed to TUNED.failed.toml, headed
    'NOT verified', and never to TUNED.toml; the exit code still says it failed."""
    cfg = tmp_path / "short.toml"
    cfg.write_text((VEHICLES / "transporter.toml").read_text().replace("t_end = 10.0", "t_end = 1.0"))
    out = tmp_path / "tuned.toml"
    code = main(["tune", "--config", str(cfg), "--out", str(out), "--keep-failed"])
    text = capsys.readouterr().out
    failed = tmp_path / "tuned.failed.toml"
    assert code == 5 and "verification FAILED" in text and not out.exists()
    assert failed.is_file() and str(failed) in text
    body = failed.read_text()
    assert "# NOT verified: the simulation" in body
    sc = load_scenario(failed)                      # every gain explicit: inspectable, loadable
    assert sc.controller.gains != Gains.corrected()
    from wipcas.cli.commands.tune import failed_path
    assert failed_path("a/b.toml") == "a/b.failed.toml" and failed_path("x") == "x.failed.toml"
