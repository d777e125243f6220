"""Tests for wipcas.control.trajectory (reference trajectories, Sections 3 and 6)."""
from __future__ import annotations

import dataclasses
import math
import pickle

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wipcas.control.trajectory import (REF_NAMES, Trajectory, TrajectoryKind, initial_posture,
                                       make_trajectory)

SETTINGS = settings(max_examples=30, deadline=None)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


omega_nonzero = st.one_of(st.floats(0.1, 2.0), st.floats(-2.0, -0.1))

circles = st.builds(lambda r, w: make_trajectory("circle", radius=r, omega=w),
                    st.floats(0.2, 5.0), omega_nonzero)
lines = st.builds(lambda s, h: make_trajectory("line", speed=s, heading=h),
                  st.floats(0.1, 3.0), st.floats(-10.0, 10.0))
figure8s = st.builds(lambda a, w: make_trajectory("figure8", size=a, omega=w),
                     st.floats(0.2, 5.0), st.floats(0.1, 2.0))
#: The kinematically consistent (nonholonomic) references.
consistent = st.one_of(circles, lines, figure8s)
times = st.floats(0.0, 30.0)


def _symbolic_derivatives(traj):
    """Exact (CasADi) first and second time derivatives of x_d, y_d."""
    t = ca.SX.sym("t")
    ref = traj.reference(t)
    xd1 = ca.jacobian(ref["x_d"], t)
    yd1 = ca.jacobian(ref["y_d"], t)
    xd2 = ca.jacobian(xd1, t)
    yd2 = ca.jacobian(yd1, t)
    return ca.Function("d", [t], [xd1, yd1, xd2, yd2])


# ------------------------------------------------------------------ kinematic consistency
@SETTINGS
@given(consistent, times)
def test_rates_match_finite_differences(traj, t):
    h = 1e-5
    r = traj.evaluate(np.array([t - h, t, t + h]))
    fd = {k: (r[k][2] - r[k][0]) / (2 * h) for k in REF_NAMES}
    mid = {k: r[k][1] for k in REF_NAMES}
    scale = 1.0 + abs(mid["v_d"]) + abs(mid["omega_d"])
    tol = 1e-6 * scale ** 3
    # positions move like a unicycle with (v_d, phi_d)
    assert fd["x_d"] == pytest.approx(mid["v_d"] * math.cos(mid["phi_d"]), abs=tol)
    assert fd["y_d"] == pytest.approx(mid["v_d"] * math.sin(mid["phi_d"]), abs=tol)
    assert fd["phi_d"] == pytest.approx(mid["omega_d"], abs=tol)
    assert fd["v_d"] == pytest.approx(mid["v_d_dot"], abs=tol)
    assert fd["omega_d"] == pytest.approx(mid["omega_d_dot"], abs=tol)


@SETTINGS
@given(consistent, times)
def test_heading_is_velocity_direction_and_nonholonomic(traj, t):
    xd1, yd1, xd2, yd2 = (float(v) for v in _symbolic_derivatives(traj)(t))
    r = {k: float(v) for k, v in traj.reference(t).items()}
    assert abs(_wrap(r["phi_d"] - math.atan2(yd1, xd1))) < 1e-9
    assert r["v_d"] == pytest.approx(math.hypot(xd1, yd1), rel=1e-12, abs=1e-12)
    # v_d [cos, sin](phi_d) = (x_d', y_d')
    assert r["v_d"] * math.cos(r["phi_d"]) == pytest.approx(xd1, abs=1e-9)
    assert r["v_d"] * math.sin(r["phi_d"]) == pytest.approx(yd1, abs=1e-9)
    # omega_d = (x'y'' - y'x'') / (x'^2 + y'^2)
    curv = (xd1 * yd2 - yd1 * xd2) / (xd1 ** 2 + yd1 ** 2)
    assert r["omega_d"] == pytest.approx(curv, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("traj", [
    make_trajectory("circle", radius=2.0, omega=0.5),
    make_trajectory("circle", radius=1.0, omega=-1.3),
    make_trajectory("figure8", size=2.0, omega=0.7),
    make_trajectory("figure8", size=0.5, omega=2.0),
    make_trajectory("line", speed=1.0, heading=3.0),
])
def test_heading_is_continuous(traj):
    ts = np.linspace(0.0, 60.0, 60001)
    r = traj.evaluate(ts)
    dt = ts[1] - ts[0]
    max_step = np.max(np.abs(r["omega_d"])) * dt * 1.01 + 1e-12
    assert np.max(np.abs(np.diff(r["phi_d"]))) <= max_step
    # and it is the integral of omega_d (trapezoid), i.e. unwrapped
    integral = r["phi_d"][0] + np.concatenate(
        [[0.0], np.cumsum(0.5 * (r["omega_d"][1:] + r["omega_d"][:-1]) * dt)])
    assert np.max(np.abs(integral - r["phi_d"])) < 1e-5


def test_circle_closed_form_and_unwrapped():
    for w in (0.5, -0.5):
        traj = make_trajectory("circle", radius=2.0, omega=w)
        ts = np.linspace(0.0, 200.0, 11)
        r = traj.evaluate(ts)
        np.testing.assert_allclose(r["phi_d"], w * ts + math.copysign(math.pi / 2, w),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(r["v_d"], 2.0 * abs(w), rtol=0, atol=1e-15)
        np.testing.assert_allclose(r["omega_d"], w, rtol=0, atol=0)
        np.testing.assert_array_equal(r["v_d_dot"], 0.0)
        np.testing.assert_array_equal(r["omega_d_dot"], 0.0)
        assert abs(r["phi_d"][-1]) > 30 * math.pi  # 16 revolutions, not wrapped


def test_line_closed_form():
    traj = make_trajectory("line", speed=1.5, heading=0.4)
    r = traj.evaluate([0.0, 2.0])
    assert r["x_d"][0] == 0.0 and r["y_d"][0] == 0.0
    assert r["x_d"][1] == pytest.approx(3.0 * math.cos(0.4))
    assert r["y_d"][1] == pytest.approx(3.0 * math.sin(0.4))
    np.testing.assert_array_equal(r["phi_d"], 0.4)
    np.testing.assert_array_equal(r["v_d"], 1.5)
    np.testing.assert_array_equal(r["omega_d"], 0.0)


@SETTINGS
@given(st.floats(0.2, 5.0), st.floats(0.1, 2.0))
def test_figure8_speed_never_vanishes(a, w):
    traj = make_trajectory("figure8", size=a, omega=w)
    ts = np.linspace(0.0, 2 * math.pi / w, 4001)
    r = traj.evaluate(ts)
    vmin = math.sqrt(7.0) / 4.0 * a * w
    assert np.min(r["v_d"]) >= vmin * (1 - 1e-12)
    assert np.min(r["v_d"]) == pytest.approx(vmin, rel=1e-3)
    np.testing.assert_allclose(r["x_d"], a * np.sin(w * ts), atol=1e-12)
    np.testing.assert_allclose(r["y_d"], a * np.sin(w * ts) * np.cos(w * ts), atol=1e-12)
    # unwrapped heading stays in [-5pi/4, pi/4] (turning number 0)
    assert np.min(r["phi_d"]) >= -1.25 * math.pi - 1e-9
    assert np.max(r["phi_d"]) <= 0.25 * math.pi + 1e-9


# ------------------------------------------------------------------ paper_printed
@SETTINGS
@given(st.floats(0.2, 5.0), omega_nonzero, times)
def test_paper_printed_is_as_printed(R, w, t):
    traj = make_trajectory("paper_printed", radius=R, omega=w)
    r = {k: float(v) for k, v in traj.reference(t).items()}
    assert r["x_d"] == pytest.approx(R * math.cos(w * t), abs=1e-12)
    assert r["y_d"] == pytest.approx(R * math.sin(w * t), abs=1e-12)
    assert r["phi_d"] == pytest.approx(w * t, abs=1e-12)
    assert r["v_d"] == pytest.approx(R, rel=1e-14)
    assert r["omega_d"] == w
    assert r["v_d_dot"] == 0.0 and r["omega_d_dot"] == 0.0


def test_paper_printed_is_inconsistent_with_unicycle():
    R, w = 2.0, 0.5
    printed = make_trajectory("paper_printed", radius=R, omega=w)
    fixed = make_trajectory("circle", radius=R, omega=w)
    xd1, yd1, _, _ = (float(v) for v in _symbolic_derivatives(printed)(1.0))
    r = {k: float(v) for k, v in printed.reference(1.0).items()}
    assert math.hypot(xd1, yd1) == pytest.approx(R * w)          # true speed
    assert abs(r["v_d"] - R * w) > 0.5                            # printed v_d = R
    assert abs(_wrap(math.atan2(yd1, xd1) - r["phi_d"])) == pytest.approx(math.pi / 2)
    # same path as the consistent circle, heading offset by pi/2, speed R|w|
    f = {k: float(v) for k, v in fixed.reference(1.0).items()}
    assert (f["x_d"], f["y_d"]) == pytest.approx((r["x_d"], r["y_d"]))
    assert f["phi_d"] - r["phi_d"] == pytest.approx(math.pi / 2)
    assert f["v_d"] == pytest.approx(R * w)


# ------------------------------------------------------------------ initial posture
def _posture_error_np(x, y, phi, x_d, y_d, phi_d):
    c, s = math.cos(phi), math.sin(phi)
    return (c * (x_d - x) + s * (y_d - y), -s * (x_d - x) + c * (y_d - y), phi_d - phi)


@SETTINGS
@given(st.one_of(consistent, st.builds(
    lambda r, w: make_trajectory("paper_printed", radius=r, omega=w),
    st.floats(0.2, 5.0), omega_nonzero)),
    st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3))
def test_initial_posture_round_trips_through_19(traj, x_e, y_e, phi_e):
    x, y, phi = initial_posture(traj, x_e, y_e, phi_e)
    r = traj.reference(0.0)
    err = _posture_error_np(x, y, phi, float(r["x_d"]), float(r["y_d"]), float(r["phi_d"]))
    assert err == pytest.approx((x_e, y_e, phi_e), abs=1e-12)


def test_initial_posture_paper_example():
    # Section 6: q_e(0) = [-0.05, 0, pi/24] on the circle R = 2
    traj = make_trajectory("circle", radius=2.0, omega=0.5)
    x, y, phi = initial_posture(traj, -0.05, 0.0, math.pi / 24)
    assert phi == pytest.approx(math.pi / 2 - math.pi / 24)
    # x_e < 0: the vehicle is 0.05 m ahead of the reference along its heading
    assert (x, y) == pytest.approx((2.0 + 0.05 * math.cos(phi), 0.05 * math.sin(phi)))


@pytest.mark.parametrize("bad", [True, "0", float("nan"), float("inf"), None])
def test_initial_posture_validation(bad):
    traj = make_trajectory("line", speed=1.0, heading=0.0)
    with pytest.raises(ValueError, match="y_e0"):
        initial_posture(traj, 0.0, bad, 0.0)
    with pytest.raises(ValueError, match="traj"):
        initial_posture("circle", 0.0, 0.0, 0.0)


# ------------------------------------------------------------------ API shape
def test_function_signature_and_order():
    traj = make_trajectory(TrajectoryKind.FIGURE8, size=1.0, omega=0.5)
    f = traj.function()
    assert isinstance(f, ca.Function)
    assert f.name() == "wip_reference"
    assert f.name_in() == ["t"] and f.name_out() == ["ref"]
    assert f.size_in(0) == (1, 1) and f.size_out(0) == (len(REF_NAMES), 1)
    assert f.is_a("SXFunction")
    assert REF_NAMES == ("x_d", "y_d", "phi_d", "v_d", "omega_d", "v_d_dot", "omega_d_dot")
    vec = np.asarray(f(0.7)).ravel()
    ref = traj.reference(0.7)
    ev = traj.evaluate(0.7)
    for i, name in enumerate(REF_NAMES):
        assert float(ref[name]) == vec[i] == float(ev[name])


def test_reference_accepts_sx_mx_float():
    traj = make_trajectory("circle", radius=2.0, omega=0.5)
    ts, tm = ca.SX.sym("t"), ca.MX.sym("t")
    rs, rm = traj.reference(ts), traj.reference(tm)
    assert all(isinstance(v, ca.SX) for v in rs.values())
    assert all(isinstance(v, ca.MX) for v in rm.values())
    fs = ca.Function("fs", [ts], [ca.vertcat(*rs.values())])
    fm = ca.Function("fm", [tm], [ca.vertcat(*rm.values())])
    np.testing.assert_allclose(np.asarray(fs(1.3)), np.asarray(fm(1.3)))
    np.testing.assert_allclose(np.asarray(fs(1.3)).ravel(),
                               [float(v) for v in traj.reference(1.3).values()])
    assert float(traj.reference(np.float64(1.3))["x_d"]) == float(traj.reference(1.3)["x_d"])
    assert float(traj.reference(1)["x_d"]) == float(traj.reference(1.0)["x_d"])


def test_evaluate_shapes():
    traj = make_trajectory("line", speed=1.0, heading=0.0)
    out = traj.evaluate(np.zeros(3))
    assert set(out) == set(REF_NAMES)
    assert all(v.shape == (3,) for v in out.values())
    assert all(v.shape == (0,) for v in traj.evaluate([]).values())
    # a 2-D array of times is a mistake (issue 10): named, with the expected shape
    with pytest.raises(ValueError, match=r"t_array has shape \(2, 3\); expected a 1-D array"):
        traj.evaluate(np.zeros((2, 3)))


def test_trajectory_is_frozen_and_keys_read_only():
    traj = make_trajectory("circle", radius=2, omega=1)
    assert traj.kind is TrajectoryKind.CIRCLE
    assert dict(traj.keys) == {"radius": 2.0, "omega": 1.0}
    assert all(type(v) is float for v in traj.keys.values())
    with pytest.raises(TypeError):
        traj.keys["radius"] = 3.0  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        traj.kind = TrajectoryKind.LINE  # type: ignore[misc]
    assert traj == Trajectory("circle", {"omega": 1.0, "radius": 2.0})
    assert hash(traj) == hash(Trajectory("circle", {"omega": 1.0, "radius": 2.0}))
    assert make_trajectory("line", speed=np.float64(1.0), heading=np.int64(0)).keys["heading"] == 0.0
    traj.function()  # populate the cache, then round-trip
    assert pickle.loads(pickle.dumps(traj)) == traj


# ------------------------------------------------------------------ validation
def test_unknown_kind_lists_valid_kinds():
    with pytest.raises(ValueError) as exc:
        make_trajectory("ellipse", radius=1.0)
    msg = str(exc.value)
    assert "'ellipse'" in msg
    for k in ("circle", "line", "figure8", "paper_printed"):
        assert k in msg
    with pytest.raises(ValueError, match="circle"):
        make_trajectory(3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="'Circle'"):
        Trajectory("Circle", {"radius": 1.0, "omega": 1.0})


@pytest.mark.parametrize("kind, keys, key, value_repr, allowed", [
    ("circle", dict(radius=0.0, omega=1.0), "radius", "0.0", "> 0"),
    ("circle", dict(radius=-2.0, omega=1.0), "radius", "-2.0", "> 0"),
    ("circle", dict(radius=2.0, omega=0.0), "omega", "0.0", "!= 0"),
    ("circle", dict(radius=2.0, omega=float("nan")), "omega", "nan", "finite"),
    ("circle", dict(radius=float("inf"), omega=1.0), "radius", "inf", "finite"),
    ("circle", dict(radius=True, omega=1.0), "radius", "True", "bool"),
    ("circle", dict(radius="2", omega=1.0), "radius", "'2'", "real number"),
    ("circle", dict(radius=None, omega=1.0), "radius", "None", "real number"),
    ("line", dict(speed=0.0, heading=0.0), "speed", "0.0", "> 0"),
    ("line", dict(speed=1.0, heading=float("-inf")), "heading", "-inf", "finite"),
    ("line", dict(speed=1.0, heading=np.bool_(False)), "heading", "False", "bool"),
    ("figure8", dict(size=1.0, omega=-1.0), "omega", "-1.0", "> 0"),
    ("figure8", dict(size=-1.0, omega=1.0), "size", "-1.0", "> 0"),
    ("paper_printed", dict(radius=2.0, omega=0.0), "omega", "0.0", "!= 0"),
])
def test_bad_values(kind, keys, key, value_repr, allowed):
    with pytest.raises(ValueError) as exc:
        make_trajectory(kind, **keys)
    msg = str(exc.value)
    assert repr(key) in msg and value_repr in msg and allowed in msg


def test_unknown_and_missing_keys():
    with pytest.raises(ValueError) as exc:
        make_trajectory("circle", radius=2.0, omega=1.0, speed=3.0)
    msg = str(exc.value)
    assert "'speed'" in msg and "3.0" in msg and "radius" in msg and "omega" in msg
    with pytest.raises(ValueError) as exc:
        make_trajectory("figure8", size=1.0)
    msg = str(exc.value)
    assert "missing" in msg and "'omega'" in msg and "> 0" in msg
    with pytest.raises(ValueError, match="keys"):
        Trajectory("line", [("speed", 1.0)])  # type: ignore[arg-type]


def test_bad_time_arguments():
    traj = make_trajectory("circle", radius=1.0, omega=1.0)
    with pytest.raises(ValueError, match="shape"):
        traj.reference(ca.SX.sym("t", 2))
    for bad in (True, "1", float("nan"), [1.0, 2.0]):
        with pytest.raises(ValueError, match="t = "):
            traj.reference(bad)
    with pytest.raises(ValueError, match="non-finite"):
        traj.evaluate([0.0, float("nan")])
    with pytest.raises(ValueError, match="t_array"):
        traj.evaluate(["a"])
    with pytest.raises(ValueError, match="boolean"):
        traj.evaluate([True, False])
