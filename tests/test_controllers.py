"""Controller laws: the printed law against a hand-written NumPy transcription of the
paper's equations, and the corrected law against the Lyapunov argument it needs."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wipcas.model import exported as model
from wipcas.control.controllers import Controller, Gains
from wipcas.model.params import Params
from wipcas.sim.scenario import Scenario
from wipcas.control.trajectory import make_trajectory

RNG = np.random.default_rng(20150601)
N_POINTS = 40


def law_function(ctrl: Controller) -> tuple[ca.Function, list[str]]:
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 7)
    a = ca.SX.sym("a", ctrl.n_adaptive)
    ref = ca.SX.sym("ref", 7)
    tau, a_dot, diag = ctrl.law(t, x, a, ref)
    names = list(diag)
    f = ca.Function("law", [t, x, a, ref], [tau, a_dot, ca.vertcat(*diag.values())])
    return f, names


def call(f, names, t, x, a, ref):
    tau, a_dot, d = f(t, x, a, ref)
    return (np.array(tau).ravel(), np.array(a_dot).ravel(),
            dict(zip(names, np.array(d).ravel())))


def random_state():
    return np.array([RNG.uniform(-3, 3), RNG.uniform(-3, 3), RNG.uniform(-math.pi, math.pi),
                     RNG.uniform(-0.5, 0.5), RNG.uniform(-1.5, 1.5), RNG.uniform(-1, 1),
                     RNG.uniform(-1.5, 1.5)])


def random_ref():
    return np.array([RNG.uniform(-3, 3), RNG.uniform(-3, 3), RNG.uniform(-math.pi, math.pi),
                     RNG.uniform(0.2, 2.0), RNG.uniform(-1, 1), RNG.uniform(-0.5, 0.5),
                     RNG.uniform(-0.5, 0.5)])


# --------------------------------------------------------------------------- NumPy transcription
CENTRES = np.array([-math.pi / 6, -math.pi / 12, 0.0, math.pi / 12, math.pi / 6])  # Section 6
WIDTH = math.pi / 24


def xi_numpy(theta, theta_dot):
    """(31) with the Section 6 memberships, inputs (theta, theta_dot), product inference."""
    m1 = np.exp(-(((theta - CENTRES) / WIDTH) ** 2))
    m2 = np.exp(-(((theta_dot - CENTRES) / WIDTH) ** 2))
    w = np.outer(m1, m2).ravel()          # rule (l1, l2), l1 slowest
    return w / w.sum()


def printed_numpy(g: Gains, x, a, ref):
    X, Y, phi, th, v, w, thd = x
    x_d, y_d, phi_d, v_d, w_d, _, _ = ref
    n = 25
    Tft, Tgt, Tfv, Tgv, Tfw, Tgw = (a[i * n:(i + 1) * n] for i in range(6))
    # (19)
    x_e = math.cos(phi) * (x_d - X) + math.sin(phi) * (y_d - Y)
    y_e = -math.sin(phi) * (x_d - X) + math.cos(phi) * (y_d - Y)
    phi_e = phi_d - phi
    # (21), sigma_i read as lambda_i
    v_c = v_d * math.cos(phi_e) + g.lambda3 * x_e
    w_c = w_d + g.lambda1 * v_d * y_e + g.lambda2 * math.sin(phi_e)
    e_v, e_w = v - v_c, w - w_c
    xi = eta = xi_numpy(th, thd)
    inv = lambda gh: gh / (gh ** 2 + g.rho)                                  # (72)
    s = thd + g.c * th                                                       # (38)
    u_th = inv(Tgt @ eta) * (-(Tft @ xi) + g.c * thd - g.k1 * math.tanh(s) - g.k2 * s)  # (43)
    u_v = inv(Tgv @ eta) * ((Tfv @ xi) - g.k3 * e_v)                         # (54)
    tau_v = u_th + u_v                                                       # (60)
    tau_w = inv(Tgw @ eta) * ((Tfw @ xi) - g.k4 * e_w)                       # (66)
    a_dot = np.concatenate([g.gamma1 * s * xi,                               # (44)
                            g.gamma2 * s * eta * u_th,                       # (45)
                            g.gamma3 * e_v * xi,                             # (55)
                            g.gamma4 * e_v * eta * u_v,                      # (56)
                            g.gamma5 * e_w * xi,                             # (67)
                            g.gamma6 * e_w * eta * tau_w])                   # (68)
    tau = np.array([(tau_v - tau_w) / 2, (tau_v + tau_w) / 2])               # (14), (15)
    return tau, a_dot, dict(s=s, u_theta=u_th, u_v=u_v, tau_v=tau_v, tau_omega=tau_w,
                            x_e=x_e, y_e=y_e, phi_e=phi_e, v_c=v_c, omega_c=w_c)


def test_printed_law_matches_paper_equations():
    ctrl = Controller.build("printed", Params.paper(), Gains.paper())
    f, names = law_function(ctrl)
    a0 = ctrl.initial_adaptive()
    for _ in range(N_POINTS):
        x, ref = random_state(), random_ref()
        a = a0 + RNG.normal(0, 0.5, a0.size)
        tau, a_dot, diag = call(f, names, 0.0, x, a, ref)
        tau_np, a_dot_np, diag_np = printed_numpy(ctrl.gains, x, a, ref)
        np.testing.assert_allclose(tau, tau_np, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a_dot, a_dot_np, rtol=1e-9, atol=1e-9)
        for k, v in diag_np.items():
            assert diag[k] == pytest.approx(v, rel=1e-9, abs=1e-9), k


def test_fuzzy_basis_matches_numpy_and_sums_to_one():
    ctrl = Controller.build("corrected", Params.paper())
    for _ in range(N_POINTS):
        th, thd = RNG.uniform(-0.6, 0.6), RNG.uniform(-0.6, 0.6)
        xi = np.array(ctrl.fuzzy.basis([th, thd])).ravel()
        np.testing.assert_allclose(xi, xi_numpy(th, thd), rtol=1e-9, atol=1e-12)
        assert xi.sum() == pytest.approx(1.0, abs=1e-12)


# --------------------------------------------------------------------------- corrected law
@pytest.fixture(scope="module")
def corrected():
    ctrl = Controller.build("corrected", Params.paper())
    f, names = law_function(ctrl)
    return ctrl, f, names


def _blocks(ctrl, a):
    n = ctrl.fuzzy.n_rules
    return {b: a[i * n:(i + 1) * n] for i, b in enumerate(ctrl.blocks)}


def test_corrected_adaptive_laws_have_lyapunov_sign(corrected):
    """Theta_hat' = +gamma s xi etc.: with Theta_tilde = Theta_hat - Theta*, this is the
    sign that cancels -s Theta_tilde^T xi in s s' (certainty equivalence)."""
    ctrl, f, names = corrected
    k = ctrl.gains
    gn = ctrl.nominal_gains_upright()
    a0 = ctrl.initial_adaptive()
    for _ in range(N_POINTS):
        x, ref = random_state(), random_ref()
        a = a0 + RNG.normal(0, 0.01, a0.size)
        _, a_dot, d = call(f, names, 0.0, x, a, ref)
        xi = xi_numpy(x[3], x[6])
        ad = _blocks(ctrl, a_dot)
        np.testing.assert_allclose(ad["Theta_f_s"], k.gamma1 * d["s"] * xi, atol=1e-12)
        np.testing.assert_allclose(ad["Theta_g_s"], k.gamma2 * gn["g_s"] ** 2 * d["s"] * xi * d["tau_v"],
                                   rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(ad["Theta_f_omega"], k.gamma5 * d["e_omega"] * xi, atol=1e-12)
        np.testing.assert_allclose(ad["Theta_g_omega"],
                                   k.gamma6 * gn["g_omega"] ** 2 * d["e_omega"] * xi * d["tau_omega"],
                                   rtol=1e-9, atol=1e-14)


def test_corrected_lyapunov_derivative_nonpositive(corrected):
    """Truth representable by the fuzzy system (f = Theta*^T xi, g = Theta*^T eta):
    V = s^2/2 + |Theta_tilde_f|^2/(2 gamma1) + |Theta_tilde_g|^2/(2 gamma2 g_s0^2) has
    V' = -k1 s tanh s - k2 s^2 - s N rho'/(ghat^2 + rho') (the last term from (72) only),
    and likewise for the omega loop."""
    ctrl, f, names = corrected
    k = ctrl.gains
    gn = ctrl.nominal_gains_upright()
    a0 = ctrl.initial_adaptive()
    n_neg = 0
    for _ in range(N_POINTS):
        x, ref = random_state(), random_ref()
        a = a0 + RNG.normal(0, 0.003, a0.size)
        tau, a_dot, d = call(f, names, 0.0, x, a, ref)
        A, Ad = _blocks(ctrl, a), _blocks(ctrl, a_dot)
        xi = xi_numpy(x[3], x[6])
        star = {b: A[b] + RNG.normal(0, 0.003, A[b].size) for b in A}      # Theta*
        tilde = {b: A[b] - star[b] for b in A}
        # theta/v loop: s' = f_s + g_s tau_v + c theta' - c_v v_c'
        s, tv = d["s"], d["tau_v"]
        s_dot = star["Theta_f_s"] @ xi + (star["Theta_g_s"] @ xi) * tv + k.c * x[6] - k.c_v * d["v_c_dot"]
        V_dot = (s * s_dot + tilde["Theta_f_s"] @ Ad["Theta_f_s"] / k.gamma1
                 + tilde["Theta_g_s"] @ Ad["Theta_g_s"] / (k.gamma2 * gn["g_s"] ** 2))
        N = -d["fhat_s"] - k.c * x[6] + k.c_v * d["v_c_dot"] - k.k1 * math.tanh(s) - k.k2 * s
        rho = k.rho * gn["g_s"] ** 2
        expected = -k.k1 * s * math.tanh(s) - k.k2 * s * s - s * N * rho / (d["ghat_s"] ** 2 + rho)
        assert V_dot == pytest.approx(expected, rel=1e-7, abs=1e-9)
        n_neg += V_dot <= 0
        # omega loop: e_w' = f_w + g_w tau_w - omega_c'
        e, tw = d["e_omega"], d["tau_omega"]
        e_dot = star["Theta_f_omega"] @ xi + (star["Theta_g_omega"] @ xi) * tw - d["omega_c_dot"]
        V4_dot = (e * e_dot + tilde["Theta_f_omega"] @ Ad["Theta_f_omega"] / k.gamma5
                  + tilde["Theta_g_omega"] @ Ad["Theta_g_omega"] / (k.gamma6 * gn["g_omega"] ** 2))
        Nw = -d["fhat_omega"] + d["omega_c_dot"] - k.k4 * e
        rw = k.rho * gn["g_omega"] ** 2
        exp4 = -k.k4 * e * e - e * Nw * rw / (d["ghat_omega"] ** 2 + rw)
        assert V4_dot == pytest.approx(exp4, rel=1e-7, abs=1e-9)
        assert V4_dot <= 1e-3 * abs(e * Nw)
    assert n_neg >= 0.9 * N_POINTS


def test_corrected_sliding_surface_decreases_with_perfect_estimates(corrected):
    """Along the true plant (derived model) with fhat, ghat set to the true f_s, g_s,
    f_omega, g_omega at the current state: s s' < 0 and e_w e_w' < 0, with s' and
    e_w' taken by central differences along the closed loop (independent of the
    controller's own v_c', omega_c')."""
    ctrl, f, names = corrected
    k = ctrl.gains
    p = Params.paper().as_vector()
    traj = make_trajectory("circle", radius=2.0, omega=0.5)
    ref_f = traj.function()
    plant = model.plant("derived")
    sub = model.subsystems("derived")
    n = ctrl.fuzzy.n_rules
    h = 1e-6
    for _ in range(N_POINTS):
        t = RNG.uniform(0, 20)
        x = random_state()
        x[3] = RNG.uniform(-0.3, 0.3)
        ref = np.array(ref_f(t)).ravel()
        tr = sub(x=x, p=p)
        fs = float(tr["f_theta"]) + k.c_v * float(tr["f_v"])
        gs = float(tr["g_theta"]) + k.c_v * float(tr["g_v"])
        # xi sums to one, so Theta = value * ones gives exactly that estimate
        a = np.concatenate([np.full(n, fs), np.full(n, gs),
                            np.full(n, float(tr["f_omega"])), np.full(n, float(tr["g_omega"]))])
        tau, _, d = call(f, names, t, x, a, ref)
        assert d["fhat_s"] == pytest.approx(fs) and d["ghat_s"] == pytest.approx(gs)
        xdot = np.array(plant(x, tau, p)).ravel()

        def sig(dt):
            tt, xx = t + dt, x + dt * xdot
            _, _, dd = call(f, names, tt, xx, a, np.array(ref_f(tt)).ravel())
            return dd["s"], dd["e_omega"]

        (sp, ep), (sm, em) = sig(h), sig(-h)
        s_dot, e_dot = (sp - sm) / (2 * h), (ep - em) / (2 * h)
        s, e = d["s"], d["e_omega"]
        target_s = -k.k1 * math.tanh(s) - k.k2 * s
        target_e = -k.k4 * e
        # (72) perturbs g tau by the factor ghat^2/(ghat^2 + rho g0^2) ~ 1 - 1e-3
        N = abs(d["tau_v"] * gs) + 1.0
        assert s_dot == pytest.approx(target_s, abs=3e-3 * N + 1e-5)
        assert e_dot == pytest.approx(target_e, abs=3e-3 * (abs(d["tau_omega"] * float(tr["g_omega"])) + 1) + 1e-5)
        if abs(s) > 1e-2:
            assert s * s_dot < 0
        if abs(e) > 1e-2:
            assert e * e_dot < 0


def test_paper_scenario_uses_these_gains():
    assert Scenario.paper("printed").controller.gains == Gains.paper()
    assert Scenario.paper("corrected").controller.gains == Gains.corrected()
