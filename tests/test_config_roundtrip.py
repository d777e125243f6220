"""io.config's promise: loading the TOML that scenario_to_toml writes gives an equal
Scenario: the fuzzy system included ([controller.fuzzy])."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wipcas.base.errors import ConfigError
from wipcas.control.controllers import Controller, ControllerVariant
from wipcas.control.fuzzy import FuzzySystem
from wipcas.io import shipped
from wipcas.io.config import load_scenario, scenario_to_toml
from wipcas.model.params import PARAM_NAMES, Params
from wipcas.sim.scenario import Initial, Noise, Push, Scenario


def _roundtrip(sc: Scenario, tmp_path, name="s.toml") -> Scenario:
    path = tmp_path / name
    path.write_text(scenario_to_toml(sc), encoding="utf-8")
    return load_scenario(path)


@pytest.mark.parametrize("name", shipped.names())
def test_shipped_scenarios_round_trip(name, tmp_path):
    sc = load_scenario(name, require_gains=False)   # the vehicles/ files without gains too
    assert _roundtrip(sc, tmp_path) == sc


def _fuzzy_row(n):
    centres = st.lists(st.floats(-3, 3, allow_nan=False), min_size=n, max_size=n).map(sorted)
    widths = st.lists(st.floats(0.01, 2.0), min_size=n, max_size=n)
    return st.tuples(centres, widths)


fuzzy_systems = st.tuples(st.integers(1, 5), st.integers(1, 5)).flatmap(
    lambda ns: st.tuples(_fuzzy_row(ns[0]), _fuzzy_row(ns[1]))).map(
    lambda rows: FuzzySystem(centres=(rows[0][0], rows[1][0]), widths=(rows[0][1], rows[1][1])))

positive = st.floats(0.05, 20.0)
#: lengths of a plausible vehicle (r, l, d in metres: a 6 m track reads as millimetres and is
#: refused by wipcas.model.plausibility)
LENGTHS = ("r", "l", "d")
vehicles = st.fixed_dictionaries(
    {k: (st.floats(0.05, 2.0) if k in LENGTHS else positive) for k in PARAM_NAMES}).map(
    lambda v: Params(**v))


@st.composite
def scenarios(draw):
    variant = draw(st.sampled_from([ControllerVariant.CORRECTED, ControllerVariant.PRINTED,
                                    ControllerVariant.LQR]))
    vehicle = draw(vehicles)
    nominal = draw(st.one_of(st.just(vehicle), vehicles))
    limit = draw(st.one_of(st.just(math.inf), positive))
    ctrl = Controller.build(variant, nominal, fuzzy=draw(fuzzy_systems), torque_limit=limit)
    base = Scenario.paper(variant.value if variant is not ControllerVariant.LQR else "corrected")
    initial = Initial(x_e=draw(st.floats(-1, 1)), theta=draw(st.floats(-1.5, 1.5)),
                      theta_dot=draw(st.floats(-2, 2)))
    noise = draw(st.one_of(st.just(Noise()), st.builds(
        Noise, theta=st.floats(0, 0.01), v=st.floats(0, 0.1), seed=st.integers(0, 2**63 - 1))))
    push = draw(st.one_of(st.none(), st.builds(Push, t=st.integers(1, 1999).map(lambda k: k / 100),
                                              theta_dot=st.floats(-1, 1))))
    return replace(base, vehicle=vehicle, controller=ctrl, initial=initial, noise=noise,
                   push=push, name=draw(st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True)))


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sc=scenarios())
def test_random_scenarios_round_trip(sc, tmp_path):
    back = _roundtrip(sc, tmp_path)
    assert back.controller.fuzzy == sc.controller.fuzzy
    assert back == sc


def test_a_non_default_fuzzy_system_is_written_and_read(tmp_path):
    fz = FuzzySystem(centres=((-0.3, 0.0, 0.3), (-1.0, 1.0)), widths=((0.1, 0.2, 0.1), (0.5, 0.5)))
    sc = Scenario.paper("corrected")
    sc = replace(sc, controller=replace(sc.controller, fuzzy=fz))
    text = scenario_to_toml(sc)
    assert "[controller.fuzzy]" in text
    back = _roundtrip(sc, tmp_path)
    assert back.controller.fuzzy == fz != FuzzySystem.section6(2)
    assert back.controller.n_adaptive == sc.controller.n_adaptive == 4 * 6   # 4 blocks x 6 rules
    assert back == sc


@pytest.mark.parametrize("table, match", [
    ('centres = [[0.0]]\nwidths = [[0.1]]', r"\[controller\.fuzzy\]\.centres = .*2 arrays"),
    ('centres = [[0.0], [0.0]]', r"\[controller\.fuzzy\]\.widths = \(missing\)"),
    ('centres = [[0.0], [0.0]]\nwidths = [[0.1], [-0.1]]', r"\[controller\.fuzzy\]\.widths\[1\]\[0\]"),
    ('centres = [[0.0], [0.0]]\nwidths = [[0.1], [0.1, 0.2]]', r"\[controller\.fuzzy\]\.widths\[1\]"),
    ('centres = [[0.0], ["a"]]\nwidths = [[0.1], [0.1]]', r"\[controller\.fuzzy\]\.centres\[1\]\[0\]"),
    ('centres = [[0.0], [0.0]]\nwidths = [[0.1], [0.1]]\nsigma = 1', r"\[controller\.fuzzy\]\.sigma"),
])
def test_bad_fuzzy_tables_name_file_and_key(tmp_path, table, match):
    path = tmp_path / "bad.toml"
    path.write_text('[vehicle]\npreset = "paper"\n[trajectory]\nkind = "circle"\nradius = 2.0\n'
                    f'omega = 0.5\n[controller.fuzzy]\n{table}\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=match) as info:
        load_scenario(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)
