"""Tests for wipcas.model.params: the Section 6 parameter set, the vector order shared with
derive/ and the exported functions, validation of every field, and the derived
quantities m_v, J_theta, J_v, Omega of Section 2.3."""
from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from derive import printed as pr
from derive import symbols as dsym
from wipcas.model.params import PARAM_NAMES, Params

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)

PAPER = {  # Section 6; J_c = m_c r^2 / 2 and g = 9.81 are the documented wipcas choices
    "m_p": 3.0, "m_c": 5.0, "m_w": 1.0, "J_w": 1.5, "J_phi": 1.5,
    "J_c": 0.625, "r": 0.5, "l": 1.0, "d": 1.0, "g": 9.81,
}


def _word(name: str) -> re.Pattern:
    """``name`` as a whole identifier (so 'l' does not match inside 'real')."""
    return re.compile(r"(?<![A-Za-z0-9_])" + re.escape(name) + r"(?![A-Za-z0-9_])")


# ------------------------------------------------------------------ values and order
def test_paper_values():
    p = Params.paper()
    assert p.as_dict() == PAPER
    for k, v in PAPER.items():
        assert getattr(p, k) == v and type(getattr(p, k)) is float
    # the values printed in the paper are those transcribed in derive/printed.py
    for k, v in pr.SECTION6.items():
        assert getattr(p, k) == v, k
    # the paper is silent on J_c and g; the documented choice is J_c = m_c r^2 / 2
    assert p.J_c == 0.5 * p.m_c * p.r**2


def test_as_vector_order():
    assert PARAM_NAMES == ("m_p", "m_c", "m_w", "J_w", "J_phi", "J_c", "r", "l", "d", "g")
    assert list(PARAM_NAMES) == dsym.P_NAMES
    assert [f.name for f in dataclasses.fields(Params)] == list(PARAM_NAMES)
    p = Params.paper()
    vec = p.as_vector()
    assert isinstance(vec, np.ndarray) and vec.dtype == float and vec.shape == (10,)
    np.testing.assert_array_equal(vec, [PAPER[k] for k in PARAM_NAMES])
    # distinct values in every slot: the order itself is checked, not just the set
    q = Params(**{k: float(i + 1) for i, k in enumerate(PARAM_NAMES)})
    np.testing.assert_array_equal(q.as_vector(), np.arange(1.0, 11.0))
    assert Params.from_vector(np.arange(1.0, 11.0)) == q


def test_as_vector_order_matches_exported_functions():
    manifest = json.loads((ROOT / "generated" / "manifest.json").read_text())
    doc = manifest["orders"]["p"]
    listed = doc[doc.index("[", doc.index("=")) + 1: doc.index("]", doc.index("="))]
    assert [s.strip() for s in listed.split(",")] == list(PARAM_NAMES)


@SETTINGS
@given(st.lists(st.floats(1e-6, 1e6), min_size=10, max_size=10))
def test_vector_and_mapping_round_trip(values):
    p = Params.from_vector(values)
    np.testing.assert_array_equal(p.as_vector(), values)
    assert Params.from_mapping(p.as_dict()) == p
    assert list(p.as_dict()) == list(PARAM_NAMES)


@pytest.mark.parametrize("bad", [np.ones(9), np.ones(11), []])
def test_from_vector_wrong_length(bad):
    with pytest.raises(ValueError, match="expected 10"):
        Params.from_vector(bad)


def test_frozen():
    p = Params.paper()
    for name in PARAM_NAMES:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(p, name, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m_p = 1.0
    assert p == Params.paper()
    assert hash(p) == hash(Params.paper())


def test_numpy_and_int_scalars_are_accepted_as_float():
    vals = {**PAPER, "m_p": np.float32(3.0), "m_c": np.int64(5), "l": 1}
    p = Params(**vals)
    assert p == Params.paper()
    assert all(type(getattr(p, k)) is float for k in PARAM_NAMES)


# ------------------------------------------------------------------ validation
BAD_VALUES = [
    pytest.param(0.0, "0.0", id="zero"),
    pytest.param(0, "0", id="int-zero"),
    pytest.param(-0.0, "-0.0", id="minus-zero"),
    pytest.param(-2.5, "-2.5", id="negative"),
    pytest.param(float("nan"), "nan", id="nan"),
    pytest.param(float("inf"), "inf", id="+inf"),
    pytest.param(float("-inf"), "-inf", id="-inf"),
    pytest.param("1.5", "'1.5'", id="string"),
    pytest.param(True, "True", id="bool-true"),
    pytest.param(False, "False", id="bool-false"),
    pytest.param(None, "None", id="none"),
]


@pytest.mark.parametrize("name", PARAM_NAMES)
@pytest.mark.parametrize("value, shown", BAD_VALUES)
def test_each_field_rejects_bad_values(name, value, shown):
    with pytest.raises(ValueError) as exc:
        Params(**{**PAPER, name: value})
    msg = str(exc.value)
    assert _word(name).search(msg), f"message does not name {name}: {msg!r}"
    # the message names no other field
    others = [o for o in PARAM_NAMES if o != name and _word(o).search(msg)]
    assert not others, f"message for {name} names {others}: {msg!r}"
    assert shown in msg, f"message does not show the value {shown}: {msg!r}"


@pytest.mark.parametrize("name", PARAM_NAMES)
def test_replace_validates_again(name):
    p = Params.paper()
    assert getattr(p.replace(**{name: 7.0}), name) == 7.0
    with pytest.raises(ValueError, match=re.escape(name)):
        p.replace(**{name: -1.0})
    with pytest.raises(ValueError, match="unknown"):
        p.replace(J_v=1.0)


@pytest.mark.parametrize("name", PARAM_NAMES)
def test_from_vector_validates(name):
    vec = Params.paper().as_vector()
    vec[PARAM_NAMES.index(name)] = -1.0
    with pytest.raises(ValueError) as exc:
        Params.from_vector(vec)
    assert _word(name).search(str(exc.value))


def test_from_mapping_unknown_keys():
    with pytest.raises(ValueError) as exc:
        Params.from_mapping({**PAPER, "J_v": 1.0, "mass": 2.0}, where="scenario [params]")
    msg = str(exc.value)
    assert "unknown" in msg and "'J_v'" in msg and "'mass'" in msg
    assert "scenario [params]" in msg


@pytest.mark.parametrize("name", PARAM_NAMES)
def test_from_mapping_missing_key(name):
    vals = {k: v for k, v in PAPER.items() if k != name}
    with pytest.raises(ValueError) as exc:
        Params.from_mapping(vals, where="cfg")
    msg = str(exc.value)
    assert "missing" in msg and repr(name) in msg and "cfg" in msg
    others = [o for o in PARAM_NAMES if o != name and repr(o) in msg]
    assert not others


def test_from_mapping_validates_values():
    with pytest.raises(ValueError, match="J_c"):
        Params.from_mapping({**PAPER, "J_c": float("nan")})
    assert Params.from_mapping(PAPER) == Params.paper()


# ------------------------------------------------------------------ derived quantities
def test_derived_quantities_paper():
    p = Params.paper()
    assert p.m_v == pytest.approx(3 + 5 + 2 * 1 + 2 * 1.5 / 0.25, rel=1e-15)  # 22 kg
    assert p.m_v == pytest.approx(22.0, rel=1e-15)
    assert p.J_theta == pytest.approx(0.625 + 3 * 1**2, rel=1e-15)  # 3.625
    assert p.J_v == pytest.approx(1.5 - 0.5 * (1 + 1.5 / 0.25) * 1**2, rel=1e-15)  # -2.0
    assert p.J_v == pytest.approx(-2.0, rel=1e-15)
    assert p.Omega(0.0) == pytest.approx(22 * 3.625 - 9.0, rel=1e-15)  # 70.75
    assert p.Omega(math.pi / 2) == pytest.approx(22 * 3.625, rel=1e-15)
    assert p.Omega(math.pi / 3) == pytest.approx(22 * 3.625 - 9.0 * 0.25, rel=1e-14)
    assert p.Omega(-1.1) == pytest.approx(p.Omega(1.1), rel=1e-15)


@SETTINGS
@given(st.lists(st.floats(1e-2, 1e2), min_size=10, max_size=10), st.floats(-10, 10))
def test_derived_quantities_formulas(values, theta):
    p = Params.from_vector(values)
    m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g = values
    m_v = m_p + m_c + 2 * m_w + 2 * J_w / r**2
    J_theta = J_c + m_p * l**2
    assert p.m_v == pytest.approx(m_v, rel=1e-13)
    assert p.J_theta == pytest.approx(J_theta, rel=1e-13)
    assert p.J_v == pytest.approx(J_phi - 0.5 * (m_w + J_w / r**2) * d**2,
                                  rel=1e-12, abs=1e-12 * (J_phi + (m_w + J_w / r**2) * d**2))
    Om = m_v * J_theta - m_p**2 * l**2 * math.cos(theta) ** 2
    assert p.Omega(theta) == pytest.approx(Om, rel=1e-12)
    assert p.Omega(theta) > 0  # Omega is the determinant of a positive-definite block


def test_consistency_issues_paper():
    issues = Params.paper().consistency_issues()
    assert len(issues) == 2
    wheel = [s for s in issues if "J_w" in s and "m_w*r^2" in s]
    yaw = [s for s in issues if "J_v" in s]
    assert len(wheel) == 1 and len(yaw) == 1
    assert "1.5" in wheel[0] and "0.25" in wheel[0]        # J_w = 1.5 > m_w r^2 = 0.25
    assert "-2" in yaw[0] and "< 0" in yaw[0]              # J_v = -2 kg m^2


def test_consistency_issues_each_alone():
    p = Params.paper()
    assert p.replace(J_w=0.2, J_phi=5.0).consistency_issues() == []
    only_wheel = p.replace(J_phi=10.0).consistency_issues()      # J_v = 10 - 3.5 > 0
    assert len(only_wheel) == 1 and "J_w" in only_wheel[0]
    only_yaw = p.replace(J_w=0.2).consistency_issues()           # J_v = 1.5 - 0.5*(1+0.8) = 0.6 > 0
    assert only_yaw == []
    only_yaw = p.replace(J_w=0.2, J_phi=0.5).consistency_issues()  # J_v = 0.5 - 0.9 < 0
    assert len(only_yaw) == 1 and "J_v" in only_yaw[0]
    # boundary: a thin ring J_w = m_w r^2 is allowed
    assert p.replace(J_w=0.25, J_phi=10.0).consistency_issues() == []
