"""wipcas.base.validation: one module, one message format, used by every layer."""
from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from wipcas.base import validation as v
from wipcas.base.errors import ConfigError

PKG = Path(v.__file__).resolve().parents[1]
HUGE = 10**400


@pytest.mark.parametrize("x, ok", [(1, True), (1.5, True), (np.float32(2), True), (np.int64(3), True),
                                   (True, False), (np.bool_(False), False), ("1", False),
                                   (None, False), (np.array(1.0), False), (1j, False)])
def test_is_real(x, ok):
    assert v.is_real(x) is ok


@pytest.mark.parametrize("check, value, text", [
    (v.positive, -1, "f.x = -1: must be a finite number > 0"),
    (v.positive, 0.0, "f.x = 0.0: must be a finite number > 0"),
    (v.positive, "2", "f.x = '2': must be a finite number > 0 (got str)"),
    (v.positive, True, "f.x = True: must be a finite number > 0 (got bool)"),
    (v.positive, math.nan, "f.x = nan: must be a finite number > 0 (nan and inf are not allowed)"),
    (v.nonnegative, -0.5, "f.x = -0.5: must be a finite number >= 0"),
    (v.finite, math.inf, "f.x = inf: must be a finite number (nan and inf are not allowed)"),
    (v.upright, 1.6, "f.x = 1.6: must satisfy |theta| < pi/2 (upright)"),
    (v.upright, -math.pi / 2, f"f.x = {-math.pi / 2!r}: must satisfy |theta| < pi/2 (upright)"),
    (v.noise_std, -0.1, "f.x = -0.1: must be a standard deviation >= 0, in the state's unit"),
])
def test_one_message_format(check, value, text):
    with pytest.raises(ValueError) as info:
        check("f.x", value)
    assert str(info.value) == text


@pytest.mark.parametrize("check", [v.positive, v.nonnegative, v.finite, v.upright, v.noise_std,
                                   v.positive_or_inf])
def test_huge_int_is_a_value_error_naming_the_field(check):
    with pytest.raises(ValueError, match=r"^f\.x = .*beyond the floating-point range\)$") as info:
        check("f.x", HUGE)
    assert not isinstance(info.value, OverflowError)
    assert len(str(info.value)) < 200                      # the value is shortened
    with pytest.raises(ValueError, match="about 5,001 digits"):
        check("f.x", 10**5000)                             # beyond Python's int -> str limit


def test_accepted_values_are_floats():
    assert v.positive("a", 2) == 2.0 and type(v.positive("a", np.int64(2))) is float
    assert v.upright("a", -1.5) == -1.5 and v.noise_std("a", 0) == 0.0
    assert v.positive_or_inf("a", math.inf) == math.inf
    with pytest.raises(ValueError):
        v.positive_or_inf("a", math.nan)
    assert v.in_range("a", 0.5, 0, 1, open_lo=True) == 0.5
    with pytest.raises(ValueError, match="0 < x <= 1"):
        v.in_range("a", 0, 0, 1, open_lo=True)


def test_integer():
    assert v.integer("n", np.int64(3), 1, 5) == 3
    for bad in (0, 6, 2.0, True, "3"):
        with pytest.raises(ValueError, match=r"^n = .*: must be an integer >= 1 and <= 5$"):
            v.integer("n", bad, 1, 5)


def test_error_class_and_show_are_the_callers():
    with pytest.raises(ConfigError, match=r'^a\.toml: \[x\]\.y = "s": must be a finite number > 0'):
        v.positive("a.toml: [x].y", "s", show=lambda x: '"s"', error=ConfigError)


def test_validation_imports_nothing_from_wipcas():
    tree = ast.parse((PKG / "base" / "validation.py").read_text(encoding="utf-8"))
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(m and m.split(".")[0] == "wipcas" for m in mods), mods


def test_real_number_check_is_defined_once():
    """``_is_real`` / ``finite_float`` / ``show_value`` live in base.validation only."""
    defs = []
    for path in PKG.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        defs += [(path.relative_to(PKG).as_posix(), m) for m in
                 re.findall(r"^def (_is_real|is_real|finite_float|show_value)\(", text, re.M)]
    assert sorted(defs) == [("base/validation.py", "finite_float"), ("base/validation.py", "is_real"),
                            ("base/validation.py", "show_value")]


@pytest.mark.parametrize("build, where", [
    (lambda: __import__("wipcas.model.params", fromlist=["Params"]).Params.paper().replace(m_p=HUGE),
     "Params.m_p"),
    (lambda: __import__("wipcas.sim.scenario", fromlist=["x"]).SimOptions(t_end=HUGE), "sim.t_end"),
    (lambda: __import__("wipcas.sim.scenario", fromlist=["x"]).Initial(theta=HUGE), "initial.theta"),
    (lambda: __import__("wipcas.sim.scenario", fromlist=["x"]).Initial(theta=2.0), "initial.theta"),
    (lambda: __import__("wipcas.sim.scenario", fromlist=["x"]).Noise(v=HUGE), "noise.v"),
    (lambda: __import__("wipcas.sim.scenario", fromlist=["x"]).Noise(v=-1.0), "noise.v"),
    (lambda: __import__("wipcas.control.planner", fromlist=["x"]).PlannerGains(HUGE, 1.0, 1.0),
     "PlannerGains.lambda1"),
    (lambda: __import__("wipcas.control.lqr", fromlist=["x"]).LqrGains(
        *([HUGE] + [1.0] * 7)), "controller.q_v"),
    (lambda: __import__("wipcas.studies.spec", fromlist=["x"]).MonteCarloSpec(torque_limit=HUGE),
     "montecarlo.torque_limit"),
    (lambda: __import__("wipcas.sim.discrete", fromlist=["x"]).simulate_discrete(dt=HUGE),
     "simulate_discrete(dt="),
    (lambda: __import__("wipcas.sim.discrete", fromlist=["x"]).simulate_discrete(tau_max=HUGE),
     "simulate_discrete(tau_max="),
])
def test_every_layer_reports_in_the_one_format(build, where):
    with pytest.raises(ValueError) as info:
        build()
    assert str(info.value).startswith(where if where.endswith("=") else f"{where} = "), str(info.value)
    assert not isinstance(info.value, OverflowError)
