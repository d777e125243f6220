"""Tests for wipcas.control.planner (closed-loop trajectory planner, eqs (19)-(24))."""
from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wipcas.control.planner import (PlannerGains, error_dynamics, lyapunov_V1, planner,
                                    planner_rates, posture_error)
from wipcas.control.trajectory import initial_posture, make_trajectory

SETTINGS = settings(max_examples=30, deadline=None)

reals = st.floats(-3.0, 3.0)
gains_st = st.builds(PlannerGains, st.floats(0.2, 5.0), st.floats(0.2, 5.0), st.floats(0.2, 5.0))


def _f(*values):
    return tuple(float(v) for v in values)


# ------------------------------------------------------------------ (19)
def test_posture_error_known_values():
    # vehicle at the origin heading +y, reference 1 m ahead of it
    assert _f(*posture_error(0, 0, math.pi / 2, 0, 1, math.pi / 2)) == pytest.approx((1, 0, 0))
    # reference 1 m to the vehicle's left
    assert _f(*posture_error(0, 0, 0, 0, 1, 0.3)) == pytest.approx((0, 1, 0.3))
    assert _f(*posture_error(1, 2, 0.0, 4, 6, 0.0)) == pytest.approx((3, 4, 0))


@SETTINGS
@given(st.tuples(*[reals] * 6), st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))
def test_posture_error_is_frame_invariant(q, tx, ty, rot):
    """(19) is the reference expressed in the vehicle frame: invariant under a
    rigid motion of the plane applied to both postures."""
    x, y, phi, xd, yd, phid = q
    c, s = math.cos(rot), math.sin(rot)
    moved = (c * x - s * y + tx, s * x + c * y + ty, phi + rot,
             c * xd - s * yd + tx, s * xd + c * yd + ty, phid + rot)
    assert _f(*posture_error(*moved)) == pytest.approx(_f(*posture_error(*q)), abs=1e-12)


# ------------------------------------------------------------------ (20) vs d/dt (19)
def _dt_of_19():
    """d/dt of (19) by CasADi jacobians along the unicycle kinematics of both
    the vehicle and a nonholonomic reference."""
    q = ca.SX.sym("q", 6)  # x, y, phi, x_d, y_d, phi_d
    v, w, vd, wd = (ca.SX.sym(n) for n in ("v", "w", "vd", "wd"))
    e = ca.vertcat(*posture_error(*[q[i] for i in range(6)]))
    qdot = ca.vertcat(v * ca.cos(q[2]), v * ca.sin(q[2]), w,
                      vd * ca.cos(q[5]), vd * ca.sin(q[5]), wd)
    edot = ca.mtimes(ca.jacobian(e, q), qdot)
    return ca.Function("edot", [q, v, w, vd, wd], [e, edot])


DT19 = _dt_of_19()


@SETTINGS
@given(st.tuples(*[reals] * 6), st.tuples(*[reals] * 4))
def test_error_dynamics_equals_derivative_of_19(q, vel):
    v, w, vd, wd = vel
    e, edot = (np.asarray(a).ravel() for a in DT19(list(q), v, w, vd, wd))
    got = _f(*error_dynamics(*e, v, w, vd, wd))
    np.testing.assert_allclose(got, edot, rtol=1e-12, atol=1e-12)
    # The y_e term printed in (23), v_d sin(phi_e) + omega x_e, is a misprint:
    misprint = vd * math.sin(e[2]) + w * e[0]
    assert misprint - edot[1] == pytest.approx(2 * w * e[0], abs=1e-12)


def test_error_dynamics_finite_differences_along_trajectories():
    """Vehicle following a shifted circle, reference a figure-8: FD of (19) in t."""
    ref = make_trajectory("figure8", size=2.0, omega=0.6)
    veh = make_trajectory("circle", radius=1.5, omega=-0.4)
    h = 1e-6
    for t in np.linspace(0.0, 12.0, 13):
        ts = np.array([t - h, t, t + h])
        r, a = ref.evaluate(ts), veh.evaluate(ts)
        e = np.array([_f(*posture_error(a["x_d"][k] + 0.3, a["y_d"][k] - 0.7, a["phi_d"][k],
                                        r["x_d"][k], r["y_d"][k], r["phi_d"][k]))
                      for k in range(3)])
        fd = (e[2] - e[0]) / (2 * h)
        got = _f(*error_dynamics(*e[1], a["v_d"][1], a["omega_d"][1],
                                 r["v_d"][1], r["omega_d"][1]))
        np.testing.assert_allclose(got, fd, atol=1e-6)


# ------------------------------------------------------------------ (21), (22), (24)
def test_planner_formula():
    g = PlannerGains(lambda1=2.0, lambda2=3.0, lambda3=5.0)
    vc, wc = _f(*planner(0.1, -0.2, 0.3, 1.5, 0.4, g))
    assert vc == pytest.approx(1.5 * math.cos(0.3) + 5.0 * 0.1)
    assert wc == pytest.approx(0.4 + 2.0 * 1.5 * -0.2 + 3.0 * math.sin(0.3))
    # zero error -> feed-forward of the reference velocities
    assert _f(*planner(0, 0, 0, 1.5, 0.4, g)) == (1.5, 0.4)


def test_lyapunov_formula():
    g = PlannerGains(lambda1=4.0, lambda2=1.0, lambda3=1.0)
    assert float(lyapunov_V1(0.3, -0.4, math.pi, g)) == pytest.approx(0.125 + 2.0 / 4.0)
    assert float(lyapunov_V1(0, 0, 0, g)) == 0.0


@SETTINGS
@given(reals, reals, st.floats(-math.pi, math.pi), reals, reals, gains_st)
def test_V1_dot_equals_24(x_e, y_e, phi_e, v_d, omega_d, g):
    """dV1/dt along (20) with (v, omega) = (v_c, omega_c) equals (24)."""
    q = ca.SX.sym("q", 3)
    V1 = lyapunov_V1(q[0], q[1], q[2], g)
    vc, wc = planner(q[0], q[1], q[2], v_d, omega_d, g)
    qdot = ca.vertcat(*error_dynamics(q[0], q[1], q[2], vc, wc, v_d, omega_d))
    V1dot = ca.Function("V1dot", [q], [ca.mtimes(ca.jacobian(V1, q), qdot)])
    got = float(V1dot([x_e, y_e, phi_e]))
    eq24 = -g.lambda3 * x_e ** 2 - g.lambda2 / g.lambda1 * math.sin(phi_e) ** 2
    assert got == pytest.approx(eq24, rel=1e-10, abs=1e-10)
    assert got <= 1e-12


@lru_cache(maxsize=None)
def _closed_loop(g: PlannerGains, v_d: float, omega_d: float, T: float = 20.0, n: int = 201):
    """cvodes integrator of (20) under ideal velocity tracking v = v_c, omega = omega_c."""
    q = ca.SX.sym("q", 3)
    vc, wc = planner(q[0], q[1], q[2], v_d, omega_d, g)
    ode = ca.vertcat(*error_dynamics(q[0], q[1], q[2], vc, wc, v_d, omega_d))
    grid = list(np.linspace(0.0, T, n)[1:])
    return ca.integrator("closed_loop", "cvodes", {"x": q, "ode": ode}, 0.0, grid,
                         {"abstol": 1e-12, "reltol": 1e-11})


def _V1_along(g, v_d, omega_d, q0):
    F = _closed_loop(g, v_d, omega_d)
    traj = np.hstack([np.reshape(q0, (3, 1)), np.asarray(F(x0=q0)["xf"])])
    V = np.array([float(lyapunov_V1(*traj[:, k], g)) for k in range(traj.shape[1])])
    return traj, V


CIRCLE = make_trajectory("circle", radius=2.0, omega=0.5)
_REF0 = CIRCLE.reference(0.0)
V_D, OMEGA_D = float(_REF0["v_d"]), float(_REF0["omega_d"])


@settings(max_examples=15, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3.0, 3.0),
       st.sampled_from([PlannerGains.paper(), PlannerGains(1.0, 3.0, 0.5),
                        PlannerGains(4.0, 0.5, 3.0)]))
def test_V1_never_increases_along_circle(x_e, y_e, phi_e, g):
    q0 = [x_e, y_e, phi_e]
    _, V = _V1_along(g, V_D, OMEGA_D, q0)
    assert np.all(np.diff(V) <= 1e-9 * (1.0 + V[:-1]))
    if V[0] > 1e-6:
        assert V[-1] < V[0]


def test_paper_initial_error_converges():
    """Section 6: q_e(0) = [-0.05, 0, pi/24], R = 2; with ideal velocity
    tracking the planner alone drives the errors to ~0 well within 15 s."""
    g = PlannerGains.paper()
    traj, V = _V1_along(g, V_D, OMEGA_D, [-0.05, 0.0, math.pi / 24])
    assert np.all(np.diff(V) <= 1e-12)
    k15 = int(round(15.0 / 0.1))
    assert np.max(np.abs(traj[:, k15])) < 1e-3
    assert V[k15] < 1e-4 * V[0]


def test_initial_posture_gives_the_requested_error():
    x, y, phi = initial_posture(CIRCLE, -0.05, 0.0, math.pi / 24)
    r = CIRCLE.reference(0.0)
    e = _f(*posture_error(x, y, phi, r["x_d"], r["y_d"], r["phi_d"]))
    assert e == pytest.approx((-0.05, 0.0, math.pi / 24), abs=1e-14)


# ------------------------------------------------------------------ planner_rates
@SETTINGS
@given(st.floats(0.0, 20.0), gains_st)
def test_planner_rates_equal_finite_differences_along_trajectories(t, g):
    """Reference: figure-8 (time-varying v_d, omega_d); vehicle: a shifted circle
    (a unicycle with its own v, omega).  d/dt of (21) evaluated on (19) vs planner_rates."""
    ref = make_trajectory("figure8", size=2.0, omega=0.5)
    veh = make_trajectory("circle", radius=1.2, omega=0.7)
    h = 1e-5
    ts = np.array([t - h, t, t + h])
    r, a = ref.evaluate(ts), veh.evaluate(ts)

    def state(k):
        e = _f(*posture_error(a["x_d"][k] - 0.4, a["y_d"][k] + 0.2, a["phi_d"][k],
                              r["x_d"][k], r["y_d"][k], r["phi_d"][k]))
        return e, r["v_d"][k], r["omega_d"][k]

    vc = [np.array(_f(*planner(*state(k)[0], state(k)[1], state(k)[2], g))) for k in (0, 2)]
    fd = (vc[1] - vc[0]) / (2 * h)
    e1, vd1, wd1 = state(1)
    got = _f(*planner_rates(*e1, a["v_d"][1], a["omega_d"][1], vd1, wd1,
                            r["v_d_dot"][1], r["omega_d_dot"][1], g))
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-5)


@SETTINGS
@given(st.tuples(*[reals] * 9), gains_st)
def test_planner_rates_equal_directional_finite_difference(z, g):
    x_e, y_e, phi_e, v, w, vd, wd, vd_dot, wd_dot = z
    qdot = np.array(_f(*error_dynamics(x_e, y_e, phi_e, v, w, vd, wd)))
    h = 1e-6

    def vc_at(s):
        q = np.array([x_e, y_e, phi_e]) + s * qdot
        return np.array(_f(*planner(*q, vd + s * vd_dot, wd + s * wd_dot, g)))

    fd = (vc_at(h) - vc_at(-h)) / (2 * h)
    got = _f(*planner_rates(x_e, y_e, phi_e, v, w, vd, wd, vd_dot, wd_dot, g))
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-6)


def test_planner_rates_closed_form_example():
    # Hand check at a simple point: v_c' = -v_d sin(phi_e) phi_e' + cos(phi_e) v_d' + l3 x_e'
    g = PlannerGains(1.0, 1.0, 2.0)
    x_e, y_e, phi_e, v, w, vd, wd, vdd, wdd = 0.0, 0.0, 0.5, 1.0, 0.2, 1.5, 0.4, 0.3, -0.1
    xe_d, ye_d, pe_d = _f(*error_dynamics(x_e, y_e, phi_e, v, w, vd, wd))
    vc_dot = -vd * math.sin(phi_e) * pe_d + math.cos(phi_e) * vdd + 2.0 * xe_d
    wc_dot = wdd + 1.0 * (vdd * y_e + vd * ye_d) + 1.0 * math.cos(phi_e) * pe_d
    got = _f(*planner_rates(x_e, y_e, phi_e, v, w, vd, wd, vdd, wdd, g))
    assert got == pytest.approx((vc_dot, wc_dot), rel=1e-12)


# ------------------------------------------------------------------ types and validation
def test_symbolic_arguments():
    xs = ca.SX.sym("x", 3)
    g = PlannerGains.paper()
    out = planner_rates(xs[0], xs[1], xs[2], 1.0, 0.5, 1.0, 0.5, 0.0, 0.0, g)
    assert all(isinstance(o, ca.SX) for o in out)
    m = ca.MX.sym("m")
    out = planner(m, 0.0, 0.0, 1.0, 0.5, g)
    assert all(isinstance(o, ca.MX) for o in out)
    f = ca.Function("f", [m], list(out))
    assert _f(*f(0.25)) == pytest.approx(_f(*planner(0.25, 0.0, 0.0, 1.0, 0.5, g)))
    assert isinstance(lyapunov_V1(0.1, 0.2, 0.3, g), ca.DM)
    assert _f(*error_dynamics(np.float64(0.1), np.array(0.2), ca.DM(0.3), 1, 1, 1, 1)) == \
        pytest.approx(_f(*error_dynamics(0.1, 0.2, 0.3, 1, 1, 1, 1)))


def test_paper_gains():
    g = PlannerGains.paper()
    assert (g.lambda1, g.lambda2, g.lambda3) == (2.0, 1.0, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.lambda1 = 3.0  # type: ignore[misc]
    assert PlannerGains(1, 2, 3).lambda3 == 3.0 and type(PlannerGains(1, 2, 3).lambda1) is float


@pytest.mark.parametrize("field", ["lambda1", "lambda2", "lambda3"])
@pytest.mark.parametrize("bad, why", [(0.0, "> 0"), (-1.0, "> 0"), (math.nan, "> 0"),
                                      (math.inf, "> 0"), (True, "bool"), ("2", "real number"),
                                      (None, "real number")])
def test_gains_validation(field, bad, why):
    kw = {"lambda1": 2.0, "lambda2": 1.0, "lambda3": 2.0, field: bad}
    with pytest.raises(ValueError) as exc:
        PlannerGains(**kw)
    msg = str(exc.value)
    assert f"PlannerGains.{field} = {bad!r}" in msg and why in msg


def test_argument_validation():
    g = PlannerGains.paper()
    with pytest.raises(ValueError, match=r"y_e = True"):
        planner(0.0, True, 0.0, 1.0, 0.5, g)
    with pytest.raises(ValueError, match=r"omega_d = nan"):
        error_dynamics(0, 0, 0, 1, 1, 1, float("nan"))
    with pytest.raises(ValueError, match=r"phi_d = 'a'"):
        posture_error(0, 0, 0, 0, 0, "a")
    with pytest.raises(ValueError, match=r"x_e has shape \(2, 1\)"):
        lyapunov_V1(ca.SX.sym("x", 2), 0, 0, g)
    with pytest.raises(ValueError, match=r"gains = .*PlannerGains"):
        planner(0, 0, 0, 1, 1, (2.0, 1.0, 2.0))
    with pytest.raises(ValueError, match=r"mix SX and MX"):
        planner(ca.SX.sym("a"), ca.MX.sym("b"), 0, 1, 1, g)
    with pytest.raises(ValueError, match=r"v_d_dot = \[1.0\]"):
        planner_rates(0, 0, 0, 1, 1, 1, 1, [1.0], 0, g)
