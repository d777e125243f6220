"""Tests for wipcas.control.fuzzy (fuzzy logic system, eqs (29)-(31))."""
from __future__ import annotations

import dataclasses
import itertools
import math
import pickle

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wipcas.control.fuzzy import SECTION6_CENTRES, SECTION6_WIDTH, FuzzySystem

SETTINGS = settings(max_examples=40, deadline=None)


@st.composite
def systems(draw, min_width=0.1, max_inputs=3, max_sets=4):
    n = draw(st.integers(1, max_inputs))
    centres, widths = [], []
    for _ in range(n):
        p = draw(st.integers(1, max_sets))
        centres.append(draw(st.lists(st.floats(-2.0, 2.0), min_size=p, max_size=p)))
        widths.append(draw(st.lists(st.floats(min_width, 2.0), min_size=p, max_size=p)))
    return FuzzySystem(centres=centres, widths=widths)


@st.composite
def system_and_point(draw, lo=-5.0, hi=5.0, **kw):
    fs = draw(systems(**kw))
    x = draw(st.lists(st.floats(lo, hi), min_size=fs.n_inputs, max_size=fs.n_inputs))
    return fs, x


def _basis_np(fs, x):
    return np.asarray(fs.basis(x), dtype=float).ravel()


def _direct_29(fs, x, theta):
    """Eq (29) term by term: sum over all rules of theta * prod mu, over sum of prod mu."""
    num = den = 0.0
    xi = []
    for r, ls in enumerate(itertools.product(*[range(p) for p in fs.set_counts])):
        w = 1.0
        for i, l in enumerate(ls):
            c, s = fs.centres[i][l], fs.widths[i][l]
            w *= math.exp(-((x[i] - c) / s) ** 2)
        xi.append(w)
        num += theta[r] * w
        den += w
    return num / den, np.array(xi) / den


# ------------------------------------------------------------------ basic properties
@SETTINGS
@given(system_and_point())
def test_basis_is_a_partition_of_unity(fx):
    fs, x = fx
    b = _basis_np(fs, x)
    assert b.shape == (fs.n_rules,)
    assert np.all(b >= 0.0)
    assert b.sum() == pytest.approx(1.0, abs=1e-12)


@SETTINGS
@given(system_and_point(lo=-2.5, hi=2.5, min_width=0.5), st.data())
def test_direct_formula_29_equals_factorised(fx, data):
    fs, x = fx
    theta = data.draw(st.lists(st.floats(-10, 10), min_size=fs.n_rules, max_size=fs.n_rules))
    f_direct, xi_direct = _direct_29(fs, x, theta)
    np.testing.assert_allclose(_basis_np(fs, x), xi_direct, rtol=1e-10, atol=1e-14)
    assert float(fs.output(theta, x)) == pytest.approx(f_direct, rel=1e-10, abs=1e-10)
    # (30): output is theta^T xi
    assert float(fs.output(theta, x)) == pytest.approx(float(np.dot(theta, _basis_np(fs, x))),
                                                       rel=1e-12, abs=1e-12)


@SETTINGS
@given(st.integers(1, 3), st.data())
def test_section6_peak_at_rule_of_the_centres(n, data):
    fs = FuzzySystem.section6(n)
    ls = data.draw(st.tuples(*[st.integers(0, 4)] * n))
    x = [SECTION6_CENTRES[l] for l in ls]
    b = _basis_np(fs, x)
    expected = np.ravel_multi_index(ls, fs.set_counts)  # l_1 slowest
    assert int(np.argmax(b)) == expected
    # lexicographic index by hand
    idx = 0
    for l in ls:
        idx = idx * 5 + l
    assert idx == expected


@SETTINGS
@given(st.data())
def test_peak_at_centres_of_well_separated_sets(data):
    n = data.draw(st.integers(1, 3))
    centres, widths, ls = [], [], []
    for _ in range(n):
        p = data.draw(st.integers(1, 4))
        w = data.draw(st.floats(0.1, 1.0))
        start = data.draw(st.floats(-3, 3))
        centres.append([start + 3 * w * k for k in range(p)])
        widths.append([w * data.draw(st.floats(0.8, 1.2)) for _ in range(p)])
        ls.append(data.draw(st.integers(0, p - 1)))
    fs = FuzzySystem(centres, widths)
    b = _basis_np(fs, [centres[i][l] for i, l in enumerate(ls)])
    assert int(np.argmax(b)) == np.ravel_multi_index(ls, fs.set_counts)


HUGE = [1e6, -1e6, 1e154, -1e200, 1e300, -1e300, 1.7e308, -math.inf, math.inf]


@SETTINGS
@given(systems(min_width=1e-3), st.data())
def test_huge_inputs_finite_and_normalised(fs, data):
    x = data.draw(st.lists(st.one_of(st.sampled_from(HUGE), st.floats(-1e3, 1e3)),
                           min_size=fs.n_inputs, max_size=fs.n_inputs))
    b = _basis_np(fs, x)
    assert np.all(np.isfinite(b))
    assert np.all(b >= 0.0)
    assert b.sum() == pytest.approx(1.0, abs=1e-12)
    theta = np.arange(fs.n_rules, dtype=float)
    assert math.isfinite(float(fs.output(theta, x)))


@pytest.mark.parametrize("x, winner", [
    ([1e6, -1e300], (4, 0)), ([-1e6, 1e300], (0, 4)), ([math.inf, -math.inf], (4, 0)),
])
def test_huge_inputs_select_outermost_set(x, winner):
    # Equal widths: far right the largest centre (PM) dominates, far left NM.
    fs = FuzzySystem.section6(2)
    e = np.zeros(25)
    e[np.ravel_multi_index(winner, (5, 5))] = 1.0
    np.testing.assert_array_equal(_basis_np(fs, x), e)


def test_naive_formula_would_fail_at_huge_inputs():
    """Documents why the factorised/softmax form (and the clamp) is needed."""
    fs = FuzzySystem.section6(1)
    c = np.array(SECTION6_CENTRES)
    with np.errstate(all="ignore"):
        mu = np.exp(-((1e6 - c) / SECTION6_WIDTH) ** 2)
        assert np.all(mu == 0.0) and np.all(np.isnan(mu / mu.sum()))
        a = -((1e300 - c) / SECTION6_WIDTH) ** 2  # the exponents overflow to -inf
        assert np.all(np.isneginf(a)) and np.all(np.isnan(a - a.max()))
    for x in (1e6, 1e300):
        b = _basis_np(fs, [x])
        assert np.all(np.isfinite(b)) and b.sum() == 1.0


@st.composite
def grid_systems(draw):
    """Systems whose distinct centres / widths are resolvably different
    (on a grid), so the saturation interval is moderate."""
    n = draw(st.integers(1, 3))
    centres, widths = [], []
    for _ in range(n):
        p = draw(st.integers(1, 4))
        centres.append([0.05 * k for k in draw(st.lists(st.integers(-40, 40), min_size=p, max_size=p))])
        widths.append([0.05 * k for k in draw(st.lists(st.integers(1, 40), min_size=p, max_size=p))])
    return FuzzySystem(centres, widths)


@SETTINGS
@given(grid_systems(), st.data())
def test_clamping_does_not_change_values(fs, data):
    """Beyond the clamp bounds the (shifted) softmax is already saturated."""
    i = data.draw(st.integers(0, fs.n_inputs - 1))
    lo, hi = fs.clamp_bounds[i]
    assert lo <= min(fs.centres[i]) and hi >= max(fs.centres[i])
    for bound, far in ((hi, hi + 1.0 + abs(hi)), (lo, lo - 1.0 - abs(lo))):
        # Reference: max-shifted softmax without clamping, in numpy (finite here).
        c, s = np.array(fs.centres[i]), np.array(fs.widths[i])
        a = -((far - c) / s) ** 2
        ref = np.exp(a - a.max())
        ref /= ref.sum()
        one = FuzzySystem([fs.centres[i]], [fs.widths[i]])
        np.testing.assert_allclose(_basis_np(one, [far]), ref, rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(_basis_np(one, [far]), _basis_np(one, [bound]))


@pytest.mark.parametrize("centres, widths", [
    ([0.0, 0.0, 8.4e-173], [1.0, 1.0, 1.0]),        # nearly identical sets
    ([0.0, 1e-17], [1.0, 1.0 + 2.3e-16]),
    ([0.5, 0.5], [1.0, 1.0 - 2.0 ** -53]),          # same centre, widths 1 ulp apart
    ([-1e150, 0.0, 1e150], [1.0, 1.0, 1.0]),        # extreme, but no gap
    ([0.0], [1e-300]),
])
def test_degenerate_but_valid_systems_stay_finite(centres, widths):
    fs = FuzzySystem([centres], [widths])
    for x in [0.0, 1.0, -1.0, 1e20, -1e20, 1e150, 1e300, -1e300, math.inf, -math.inf]:
        b = _basis_np(fs, [x])
        assert np.all(np.isfinite(b)) and np.all(b >= 0.0)
        assert b.sum() == pytest.approx(1.0, abs=1e-12)


def test_nan_input_propagates():
    fs = FuzzySystem.section6(2)
    b = _basis_np(fs, [math.nan, 0.0])
    assert np.all(np.isnan(b))


# ------------------------------------------------------------------ types
def test_symbolic_and_numeric_inputs_agree():
    fs = FuzzySystem(centres=[[-1.0, 0.0, 1.0], [0.0, 2.0]], widths=[[0.5, 0.7, 0.5], [1.0, 1.5]])
    x_num = [0.3, 1.1]
    ref = _basis_np(fs, x_num)
    xs = ca.SX.sym("x", 2)
    bs = fs.basis(xs)
    assert isinstance(bs, ca.SX) and bs.shape == (fs.n_rules, 1)
    np.testing.assert_allclose(np.asarray(ca.Function("f", [xs], [bs])(x_num)).ravel(), ref)
    xm = ca.MX.sym("x", 1, 2)  # row vectors are accepted too
    bm = fs.basis(xm)
    assert isinstance(bm, ca.MX)
    np.testing.assert_allclose(np.asarray(ca.Function("g", [xm], [bm])(ca.DM(x_num).T)).ravel(), ref)
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    bl = fs.basis([a, 1.1])
    np.testing.assert_allclose(np.asarray(ca.Function("h", [a], [bl])(0.3)).ravel(), ref)
    for x in (np.array(x_num), np.array([x_num]), ca.DM(x_num), tuple(x_num)):
        np.testing.assert_allclose(_basis_np(fs, x), ref)
    one = FuzzySystem.section6(1)
    np.testing.assert_allclose(_basis_np(one, 0.1), _basis_np(one, [0.1]))
    theta = ca.SX.sym("theta", fs.n_rules)
    y = fs.output(theta, xs)
    assert y.shape == (1, 1)
    f = ca.Function("y", [theta, xs], [y])
    th = np.linspace(-1, 1, fs.n_rules)
    assert float(f(th, x_num)) == pytest.approx(float(th @ ref))


def test_functions_for_codegen():
    fs = FuzzySystem.section6(2)
    bf, of = fs.basis_function(), fs.output_function()
    assert bf.name() == "fuzzy_basis" and bf.name_in() == ["x"] and bf.name_out() == ["xi"]
    assert bf.size_in(0) == (2, 1) and bf.size_out(0) == (25, 1)
    assert of.name_in() == ["theta", "x"] and of.size_out(0) == (1, 1)
    assert bf.is_a("SXFunction") and of.is_a("SXFunction")


# ------------------------------------------------------------------ construction
def test_section6():
    fs = FuzzySystem.section6(3)
    assert fs.n_inputs == 3 and fs.set_counts == (5, 5, 5) and fs.n_rules == 125
    assert fs.centres[0] == pytest.approx((-math.pi / 6, -math.pi / 12, 0, math.pi / 12, math.pi / 6))
    assert all(w == math.pi / 24 for row in fs.widths for w in row)
    assert FuzzySystem.section6(1).n_rules == 5


@given(systems())
@settings(max_examples=20, deadline=None)
def test_n_rules_is_product(fs):
    assert fs.n_rules == math.prod(len(c) for c in fs.centres)
    assert fs.basis(ca.SX.sym("x", fs.n_inputs)).shape == (fs.n_rules, 1)


def test_frozen_and_normalised_storage():
    fs = FuzzySystem([[0, 1]], [np.array([1, 2])])
    assert fs.centres == ((0.0, 1.0),) and fs.widths == ((1.0, 2.0),)
    assert all(type(v) is float for v in fs.widths[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        fs.centres = ((0.0,),)  # type: ignore[misc]
    assert fs == FuzzySystem(((0.0, 1.0),), ((1.0, 2.0),))
    assert hash(fs) == hash(FuzzySystem(((0.0, 1.0),), ((1.0, 2.0),)))
    fs.basis([0.5])  # populate the cache, then round-trip
    fs2 = pickle.loads(pickle.dumps(fs))
    assert fs2 == fs and fs2.clamp_bounds == fs.clamp_bounds


@pytest.mark.parametrize("centres, widths, match", [
    ([], [], r"centres = \[\] has no inputs"),
    ([[]], [[]], r"centres\[0\] = \[\] has no fuzzy sets"),
    ([[0.0]], [[0.0]], r"widths\[0\]\[0\] = 0\.0.*> 0"),
    ([[0.0, 1.0]], [[1.0, -1.0]], r"widths\[0\]\[1\] = -1\.0.*> 0"),
    ([[0.0, math.nan]], [[1.0, 1.0]], r"centres\[0\]\[1\] = nan.*finite"),
    ([[0.0]], [[math.inf]], r"widths\[0\]\[0\] = inf.*finite"),
    ([[True]], [[1.0]], r"centres\[0\]\[0\] = True.*bool"),
    ([[0.0]], [["1"]], r"widths\[0\]\[0\] = '1'"),
    ([[0.0], [1.0]], [[1.0]], r"widths has 1 inputs but centres has 2"),
    ([[0.0, 1.0]], [[1.0]], r"widths\[0\] = \(1\.0,\) has 1 entries but centres\[0\] has 2"),
    ("ab", [[1.0]], r"centres = 'ab'"),
    ([0.0], [[1.0]], r"centres\[0\] = 0\.0"),
    ([[0.0, 1e200]], [[1e-200, 1e-200]], r"more than 1e\+150 widths apart"),
    ([[0.0, 1.0, 3e155]], [[1.0, 1e5, 1.0]], r"centres\[0\] = \(0\.0, 1\.0, 3e\+155\)"),
])
def test_validation(centres, widths, match):
    with pytest.raises(ValueError, match=match):
        FuzzySystem(centres, widths)


@pytest.mark.parametrize("n", [0, -1, True, 1.5, "2"])
def test_section6_validation(n):
    with pytest.raises(ValueError, match=r"n_inputs = .*integer >= 1"):
        FuzzySystem.section6(n)


def test_wrong_lengths():
    fs = FuzzySystem.section6(2)
    for bad in ([0.0], [0.0, 1.0, 2.0], np.zeros(3), ca.SX.sym("x", 3), ca.DM.zeros(2, 2), 0.5):
        with pytest.raises(ValueError, match=r"(?s)x .*length 2"):
            fs.basis(bad)
    for bad in (["a", 0.0], [True, 0.0], np.array([True, False]), None):
        with pytest.raises(ValueError, match=r"x"):
            fs.basis(bad)
    with pytest.raises(ValueError, match=r"(?s)theta .*length 25"):
        fs.output(np.ones(24), [0.0, 0.0])
