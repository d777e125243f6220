"""The Python API of issue 10: exports, SimResult, argument checks, the nominal follows the
vehicle, simulate_discrete's validation and fall detection, matplotlib's backend."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import wipcas
from wipcas.model.exported import STATE_NAMES
from wipcas.model.params import Params

ROOT = Path(__file__).resolve().parent.parent


def test_exports_with_docstrings():
    for name in ("Scenario", "Params", "simulate", "load_scenario", "plot_all", "write_figures",
                 "SimResult", "ConfigError"):
        assert name in wipcas.__all__
        obj = getattr(wipcas, name)
        assert obj.__doc__ and obj.__doc__.strip(), name
    assert wipcas.__version__ == __import__("importlib.metadata").metadata.version("wipcas")
    assert wipcas.plots.figures.plot_all is wipcas.plot_all
    with pytest.raises(AttributeError):
        wipcas.no_such_thing


@pytest.mark.slow
def test_import_does_not_switch_the_backend():
    code = ("import matplotlib; matplotlib.use('svg'); import wipcas, wipcas.plots.figures, "
            "wipcas.sim.closedloop, wipcas.io.rundir; from wipcas.sim.scenario import Scenario; "
            "import dataclasses; sc = Scenario.paper(); "
            "sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.05)); "
            "figs = wipcas.simulate(sc).plot(); print(matplotlib.get_backend())")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "svg"


@pytest.fixture(scope="module")
def result():
    sc = wipcas.load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.5))
    return wipcas.simulate(sc)


def test_sim_result(result):
    from matplotlib.figure import Figure
    n = len(result.t)
    assert result.states.shape == (n, 7)
    for i, name in enumerate(STATE_NAMES):
        np.testing.assert_array_equal(result.states[:, i], result.columns[name])
    assert {"tau_l", "tau_r", "x_e", "fhat_s"} <= set(result.columns)
    m = result.metrics
    assert m["outcome"] in ("settled", "completed") and m["settle_dwell_s"] == 2.0
    figs = result.plot()
    assert figs and all(isinstance(f, Figure) for f in figs.values())
    assert "fig_torques" in figs


@pytest.mark.parametrize("arg, words", [
    (None, "expected a wipcas.Scenario, got NoneType"),
    ("scenarios/paper.toml", "wipcas.load_scenario(path)"),
    (Path("scenarios/paper.toml"), "wipcas.load_scenario(path)"),
    (42, "expected a wipcas.Scenario"),
])
def test_simulate_wrong_argument(arg, words):
    with pytest.raises(TypeError, match=words.replace("(", r"\(").replace(")", r"\)")):
        wipcas.simulate(arg)


def test_scenario_field_types():
    sc = wipcas.Scenario.paper()
    with pytest.raises((TypeError, ValueError), match="vehicle"):
        dataclasses.replace(sc, vehicle="paper")
    with pytest.raises((TypeError, ValueError), match="vehicle"):
        wipcas.Scenario.paper(vehicle="paper")
    with pytest.raises((TypeError, ValueError), match="trajectory"):
        dataclasses.replace(sc, trajectory=None)


def test_trajectory_evaluate_rejects_2d():
    traj = wipcas.make_trajectory("circle", radius=2.0, omega=0.5)
    with pytest.raises(ValueError, match=r"shape \(3, 2\).*1-D"):
        traj.evaluate(np.zeros((3, 2)))


def test_model_functions_check_shapes():
    from wipcas.model import exported as model
    f = model.plant()
    with pytest.raises(ValueError, match=r"argument x has shape \(6, 1\); expected \(7, 1\)"):
        f(np.zeros(6), np.zeros(2), Params.paper().as_vector())
    with pytest.raises(ValueError, match="argument x"):
        f(0.0, np.zeros(2), Params.paper().as_vector())          # no silent scalar broadcast
    with pytest.raises(ValueError, match="argument p"):
        model.subsystems()(x=np.zeros(7), p=np.ones(9))
    with pytest.raises(TypeError, match="argument u"):
        f(np.zeros(7), None, Params.paper().as_vector())
    out = np.asarray(f(np.zeros(7), np.zeros(2), Params.paper().as_vector())).ravel()
    assert out.shape == (7,) and np.all(np.isfinite(out))


def test_nominal_follows_the_vehicle():
    my = Params.paper().replace(m_p=8.0)
    sc = wipcas.Scenario.paper(vehicle=my, gains="defaults", actuation="wheel")
    assert sc.controller.nominal == my
    assert wipcas.Scenario.paper(vehicle=my, variant="printed", gains="defaults",
                                 actuation="wheel").controller.nominal == my


def test_another_vehicle_without_gains_is_an_error_not_the_paper_gains():
    """Issue 9 §3 for the Python API, as for scenario files: Section 6's gains are not
    silently used on another vehicle."""
    from wipcas.control.controllers import Gains
    from wipcas.sim.discrete import simulate_discrete
    my = Params.paper().replace(m_p=8.0)
    for call in (lambda: wipcas.Scenario.paper(vehicle=my),
                 lambda: simulate_discrete(my, t_end=0.05)):
        with pytest.raises(ValueError, match='gains="tune"'):
            call()
    with pytest.raises(ValueError, match="gains='fast'"):
        wipcas.Scenario.paper(gains="fast")
    # the paper's own vehicle keeps Section 6's gains; explicit gains are taken as given
    assert wipcas.Scenario.paper().controller.gains == Gains.corrected()
    g = dataclasses.replace(Gains.corrected(), c=2.5)
    assert wipcas.Scenario.paper(vehicle=my, gains=g, actuation="wheel").controller.gains == g


def test_tuned_gains_for_another_vehicle_settle():
    from wipcas.control.controllers import Gains
    heavy = wipcas.load_scenario("vehicles/heavy_short_tuned").vehicle
    sc = wipcas.Scenario.paper(vehicle=heavy, gains="tune", actuation="wheel")
    assert sc.name == "paper_corrected_tuned" and sc.controller.gains != Gains.corrected()
    assert wipcas.simulate(sc).metrics["outcome"] == "settled"
    assert wipcas.simulate(wipcas.Scenario.paper(vehicle=heavy, gains="defaults",
                                                 actuation="wheel")).fell


def test_simulate_discrete_nominal_follows_the_vehicle():
    from wipcas.sim.discrete import simulate_discrete
    my = Params.paper().replace(m_p=3.3)
    a = simulate_discrete(wipcas.Scenario.paper(vehicle=my, gains="defaults", actuation="wheel"),
                          t_end=0.05)
    assert a.x.shape[0] == 51
    ctrl = wipcas.Scenario.paper(vehicle=my, gains="defaults", actuation="wheel").controller
    assert ctrl.nominal == my


@pytest.mark.parametrize("kw, exc, words", [
    ({"dt": 0.0}, ValueError, "dt=0.0"),
    ({"dt": float("nan")}, ValueError, "dt=nan"),
    ({"dt": "1ms"}, TypeError, "dt='1ms'"),
    ({"t_end": -1.0}, ValueError, "t_end=-1.0"),
    ({"t_end": float("inf")}, ValueError, "t_end=inf"),
    ({"tau_max": float("nan")}, ValueError, "tau_max=nan"),
    ({"tau_max": -5.0}, ValueError, "tau_max=-5.0"),
    ({"x0": [0.0] * 6}, ValueError, r"x0=...\): has shape \(6,\)"),
    ({"x0": "zero"}, ValueError, "x0"),
])
def test_simulate_discrete_validates(kw, exc, words):
    from wipcas.sim.discrete import simulate_discrete
    with pytest.raises((exc, TypeError, ValueError), match=words):
        simulate_discrete(None, **kw)


def test_simulate_discrete_rejects_non_finite_x0():
    from wipcas.sim.closedloop import initial_state
    from wipcas.sim.discrete import simulate_discrete
    x0 = initial_state(wipcas.Scenario.paper())
    x0[4] = np.nan
    with pytest.raises(ValueError, match="x0.*finite.*index 4"):
        simulate_discrete(None, t_end=0.01, x0=x0)


def test_simulate_discrete_detects_a_fall():
    from wipcas.sim.discrete import FALL_LIMIT, simulate_discrete
    r = simulate_discrete(None, t_end=5.0, tau_max=0.5)      # too weak to hold it up
    assert r.fell and 0 < r.t_fall < 5.0 and not r.diverged
    assert abs(r.x[-1, 3]) >= FALL_LIMIT and np.all(np.abs(r.x[:-1, 3]) < FALL_LIMIT)
    assert r.t[-1] == pytest.approx(r.t_fall) and len(r.tau) == len(r.t) - 1
    ok = simulate_discrete(None, t_end=0.2)
    assert not ok.fell and ok.t_fall is None and len(ok.t) == 201


def test_load_scenario_wrong_argument():
    with pytest.raises(TypeError, match="load_scenario"):
        wipcas.load_scenario(None)
