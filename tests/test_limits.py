"""Closed-form limits of the exported plant, written by hand from the physics
(not from derive/), evaluated on generated/wip_plant*.casadi and wip_subsystems*.

With z = [v, omega, theta'], m_v = m_p + m_c + 2 m_w + 2 J_w/r^2, J_theta = J_c + m_p l^2,
Omega(theta) = m_v J_theta - m_p^2 l^2 cos^2(theta), tau_v = tau_l + tau_r,
tau_omega = tau_r - tau_l, the derived (v, theta) rows are

    m_v v' + m_p l cos(th) th'' = m_p l sin(th) (th'^2 + omega^2) + tau_v / r
    m_p l cos(th) v' + J_theta th'' = m_p l^2 sin(th) cos(th) omega^2 + m_p g l sin(th)

(the omega^2 term of the first row is the centripetal acceleration of the pendulum's
forward offset l sin(th), which the printed V_m lacks), and the yaw row is

    (J_phi + m_p l^2 sin^2 th) omega' + m_p l^2 sin(2 th) th' omega + m_p l sin(th) omega v
        = d tau_omega / (2 r).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wipcas.model import exported as model
from wipcas.model.params import Params

SETTINGS = settings(max_examples=100, deadline=None, derandomize=True, database=None)
log_pos = st.floats(-1.5, 1.5).map(lambda e: 10.0**e)
params_st = st.lists(log_pos, min_size=10, max_size=10).map(np.array)
torque = st.floats(-20.0, 20.0)


def _xdot(variant, x, u, p):
    return np.array(model.plant(variant)(x, u, p), dtype=float).ravel()


def _sub(variant, x, p):
    return dict(zip(model.subsystems(variant).name_out(),
                    (float(v) for v in model.subsystems(variant)(x, p))))


def _P(p):
    return Params.from_vector(p)


# ------------------------------------------------------------------ (a) upright, at rest
@SETTINGS
@given(p=params_st, tl=torque, tr=torque, xy=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
       phi=st.floats(-4, 4))
def test_upright_at_rest(p, tl, tr, xy, phi):
    P = _P(p)
    x = np.array([xy[0], xy[1], phi, 0.0, 0.0, 0.0, 0.0])
    xd = _xdot("derived", x, [tl, tr], p)
    tv, tw = tl + tr, tr - tl
    Om0 = P.m_v * P.J_theta - P.m_p**2 * P.l**2
    np.testing.assert_allclose(xd[:4], 0.0, atol=0)
    scale_v = P.J_theta * (abs(tl) + abs(tr)) / (P.r * Om0)
    scale_t = P.m_p * P.l * (abs(tl) + abs(tr)) / (P.r * Om0)
    assert xd[4] == pytest.approx(P.J_theta * tv / (P.r * Om0), rel=1e-11, abs=1e-12 * scale_v)
    assert xd[6] == pytest.approx(-P.m_p * P.l * tv / (P.r * Om0), rel=1e-11, abs=1e-12 * scale_t)
    # yaw: J_phi omega' = d tau_omega / (2 r); the printed B-bar has d / r
    w_scale = P.d * (abs(tl) + abs(tr)) / (P.r * P.J_phi)
    assert xd[5] == pytest.approx(P.d * tw / (2 * P.r * P.J_phi), rel=1e-11, abs=1e-12 * w_scale)
    xp = _xdot("printed", x, [tl, tr], p)
    assert xp[5] == pytest.approx(P.d * tw / (P.r * P.J_phi), rel=1e-11, abs=1e-12 * w_scale)
    # at rest upright the v and theta rows agree between derived and printed
    np.testing.assert_allclose(xp[[4, 6]], xd[[4, 6]], rtol=1e-12, atol=1e-12 * (scale_v + scale_t))


def test_upright_paper_numbers():
    """Paper set: Omega(0) = 22 * 3.625 - 9 = 70.75; tau_l = tau_r = 1 N m."""
    xd = _xdot("derived", np.zeros(7), [1.0, 1.0], Params.paper().as_vector())
    assert xd[4] == pytest.approx(3.625 * 2 / (0.5 * 70.75), rel=1e-14)
    assert xd[6] == pytest.approx(-3.0 * 2 / (0.5 * 70.75), rel=1e-14)
    assert xd[5] == 0.0
    xd = _xdot("derived", np.zeros(7), [-1.0, 1.0], Params.paper().as_vector())
    assert xd[5] == pytest.approx(1.0 * 2 / (2 * 0.5 * 1.5), rel=1e-14)  # = 4/3 rad/s^2
    assert xd[4] == 0.0 and xd[6] == 0.0


# ------------------------------------------------------------------ (b) massless pendulum
@SETTINGS
@given(p=params_st, tl=torque, tr=torque,
       x=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-4, 4), st.floats(-4, 4),
                   st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)).map(np.array))
def test_massless_pendulum_is_a_differential_drive_cart(p, tl, tr, x):
    p = p.copy()
    p[0] = 1e-12  # m_p
    P = _P(p)
    xd = _xdot("derived", x, [tl, tr], p)
    v, phi, w, thd = x[4], x[2], x[5], x[6]
    # kinematics (13)
    np.testing.assert_allclose(xd[:4], [v * np.cos(phi), v * np.sin(phi), w, thd], rtol=1e-14, atol=0)
    tv, tw = tl + tr, tr - tl
    # neglected pendulum terms are first order in m_p (bound calibrated with margin >= 10)
    first_order = 10 * P.m_p * (1 + P.l) ** 2 * (1 + P.g + x[4:] @ x[4:]) * (1 + abs(tl) + abs(tr)) \
        / min(P.m_v, P.J_phi, P.J_c, P.r)
    want_v = tv / (P.r * P.m_v)
    want_w = P.d * tw / (2 * P.r * P.J_phi)
    assert abs(xd[4] - want_v) <= 1e-12 * abs(want_v) + first_order
    assert abs(xd[5] - want_w) <= 1e-12 * abs(want_w) + first_order * (1 + P.d / P.r)
    # theta decoupled: a chassis with its centre of mass on the axle spins freely
    assert abs(xd[6]) <= first_order
    g = _sub("derived", x, p)
    assert abs(g["g_theta"]) <= first_order


# ------------------------------------------------------------------ (c) linearised pendulum
@SETTINGS
@given(p=params_st, th=st.floats(1e-7, 1e-5), sign=st.sampled_from([-1.0, 1.0]))
def test_linearised_pendulum(p, th, sign):
    th *= sign
    P = _P(p)
    x = np.array([0.0, 0.0, 0.0, th, 0.0, 0.0, 0.0])
    xd = _xdot("derived", x, [0.0, 0.0], p)
    Om0 = P.m_v * P.J_theta - P.m_p**2 * P.l**2
    lin = P.m_v * P.m_p * P.g * P.l * th / Om0
    assert xd[6] == pytest.approx(lin, rel=1e-8)  # O(theta^2) relative error
    # the cart is pushed back: v' = -m_p^2 l^2 g theta / Omega(0)
    assert xd[4] == pytest.approx(-P.m_p**2 * P.l**2 * P.g * th / Om0, rel=1e-8)
    assert xd[5] == 0.0
    # unstable: theta'' has the sign of theta
    assert np.sign(xd[6]) == np.sign(th)


def test_linearised_pendulum_paper_growth_rate():
    """Paper set: the upright equilibrium's unstable eigenvalue sqrt(m_v m_p g l / Omega(0))."""
    p = Params.paper().as_vector()
    th = 1e-6
    xd = _xdot("derived", np.array([0, 0, 0, th, 0, 0, 0.0]), [0, 0], p)
    lam2 = 22.0 * 3.0 * 9.81 * 1.0 / 70.75
    assert xd[6] / th == pytest.approx(lam2, rel=1e-9)


# ------------------------------------------------------------------ gyroscopic term
@SETTINGS
@given(p=params_st, th=st.floats(0.05, 3.0), sign=st.sampled_from([-1.0, 1.0]),
       w=st.floats(0.1, 3.0), v=st.floats(-3, 3))
def test_gyroscopic_term_in_f_v(p, th, sign, w, v):
    """theta fixed (theta' = 0), tau = 0, omega != 0: derived f_v - printed (17) f_v
    = +J_theta m_p l omega^2 sin(theta) / Omega, and derived f_theta - printed (18) f_theta
    = -m_p^2 l^2 omega^2 sin(theta) cos(theta) / Omega."""
    th *= sign
    P = _P(p)
    x = np.array([0.3, -0.2, 0.1, th, v, w, 0.0])
    der, prt = _sub("derived", x, p), _sub("printed", x, p)
    Om = P.Omega(th)
    m_p, l, g, J_th = P.m_p, P.l, P.g, P.J_theta
    s, c = np.sin(th), np.cos(th)
    # printed (17) at theta' = 0, typed from the paper
    f_v_17 = (-m_p**2 * l**3 * w**2 * s * c**2 - m_p**2 * l**2 * g * s * c) / Om
    gyro = J_th * m_p * l * w**2 * s / Om
    scale = (abs(f_v_17) + abs(gyro) + m_p**2 * l**2 * g / Om) * (1 + 1e-300)
    assert prt["f_v"] == pytest.approx(f_v_17, abs=1e-12 * scale)
    assert der["f_v"] - prt["f_v"] == pytest.approx(gyro, abs=1e-12 * scale)
    # the same centripetal term, seen from the theta row
    gyro_t = -m_p**2 * l**2 * w**2 * s * c / Om
    sc_t = abs(gyro_t) + m_p * l * (P.m_v * g + P.m_v * l * w**2) / Om
    assert der["f_theta"] - prt["f_theta"] == pytest.approx(gyro_t, abs=1e-12 * sc_t)
    # and in the plant: v' with tau = 0
    dx = _xdot("derived", x, [0, 0], p) - _xdot("printed", x, [0, 0], p)
    assert dx[4] == pytest.approx(gyro, abs=1e-12 * scale)
    # g_v and g_theta are the same in both (report: g_v, g_theta agree)
    assert der["g_v"] == pytest.approx(prt["g_v"], rel=1e-13)
    assert der["g_v"] == pytest.approx(J_th / (Om * P.r), rel=1e-12)
    assert der["g_theta"] == pytest.approx(-m_p * l * c / (Om * P.r), rel=1e-12)


def test_gyroscopic_term_paper_numbers():
    """Paper set, theta = 0.5, omega = 1, theta' = 0, tau = 0: the term is not small."""
    P = Params.paper()
    th, w = 0.5, 1.0
    x = np.array([0, 0, 0, th, 0, w, 0.0])
    dv = _sub("derived", x, P.as_vector())["f_v"] - _sub("printed", x, P.as_vector())["f_v"]
    want = 3.625 * 3.0 * 1.0 * w**2 * np.sin(th) / (22 * 3.625 - 9 * np.cos(th) ** 2)
    assert dv == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx(0.0716, abs=1e-4)  # m/s^2 for a 1 rad/s turn
    # i.e. the effect of ~0.7 N m of total wheel torque (g_v = J_theta / (Omega r))
    g_v = _sub("derived", x, P.as_vector())["g_v"]
    assert 0.5 < want / g_v < 1.0


@SETTINGS
@given(p=params_st, th=st.floats(-3, 3), w=st.floats(-3, 3), v=st.floats(-3, 3),
       thd=st.floats(-3, 3))
def test_yaw_row(p, th, w, v, thd):
    """omega' of the derived model, and the yaw input gain d/(2 r J_omega) (half the printed)."""
    P = _P(p)
    x = np.array([0.0, 0.0, 0.0, th, v, w, thd])
    der, prt = _sub("derived", x, p), _sub("printed", x, p)
    Jw = P.J_phi + P.m_p * P.l**2 * np.sin(th) ** 2
    f_w = -(P.m_p * P.l**2 * np.sin(2 * th) * thd * w + P.m_p * P.l * np.sin(th) * w * v) / Jw
    scale = (P.m_p * P.l**2 * abs(thd * w) + P.m_p * P.l * abs(w * v)) / Jw + 1e-300
    assert der["f_omega"] == pytest.approx(f_w, abs=1e-12 * scale)
    assert der["g_omega"] == pytest.approx(P.d / (2 * P.r * Jw), rel=1e-12)
    assert prt["g_omega"] == pytest.approx(2 * der["g_omega"], rel=1e-12)
