"""The paper scenario written the way a careful user would write it *without* wipcas.

NumPy + ``scipy.integrate.solve_ivp`` (RK45).  Only the plant's subsystem terms
f_omega, g_omega, f_v, g_v, f_theta, g_theta come from the SymPy derivation
(``derive.subsystems.derived_subsystems``), lambdified to NumPy; the reference
(circle), the planner (19)-(21), its rates (derived by hand below), the Gaussian
fuzzy basis (Section 6 sets, inputs theta / theta_dot, 25 rules) and the
*corrected* controller with its adaptive laws are hand-written here, mirroring
``wipcas/control/planner.py`` and ``wipcas/control/controllers.py`` (corrected variant).

Nothing of wipcas is used for the dynamics.  The initial state X0 is passed in
by the caller (the harness takes it from ``wipcas.sim.closedloop.initial_state`` as
the brief requires), as are the numeric gains / parameters, so that both sides
run exactly the same scenario.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

# ----------------------------------------------------------------- plant (SymPy -> NumPy)
SUB_KEYS = ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")


def lambdify_subsystems():
    """f(theta, v, omega, theta_dot, *p) -> (f_omega, g_omega, f_v, g_v, f_theta, g_theta).

    Parameters stay symbolic (passed at call time), like a user who wants to
    change the vehicle without re-deriving.  ``math`` is listed first so that
    scalar calls use the fast C math functions; ``numpy`` covers the rest."""
    from derive import subsystems as sub
    from derive import symbols as s

    d = sub.derived_subsystems()
    exprs = [d[k] for k in SUB_KEYS]
    used = set().union(*(e.free_symbols for e in exprs))
    state = [s.theta, s.v, s.omega, s.thetad]
    extra = used - set(state) - set(s.P)
    if extra:
        raise ValueError(f"subsystem terms depend on unexpected symbols {extra}")
    return sp.lambdify(state + list(s.P), exprs, modules=["math", "numpy"], cse=True)


# ----------------------------------------------------------------- scenario constants
@dataclass(frozen=True)
class BaselineConfig:
    p_true: tuple            # true vehicle parameters, order m_p m_c m_w J_w J_phi J_c r l d g
    p_nominal: tuple         # what the controller believes
    radius: float = 2.0      # circle reference
    omega_ref: float = 0.5
    # corrected gains (Gains.corrected())
    c: float = 3.0
    k1: float = 4.0
    k2: float = 2.0
    k4: float = 1.0
    lambda1: float = 2.0
    lambda2: float = 1.0
    lambda3: float = 2.0
    gamma1: float = 10.0
    gamma2: float = 1.0
    gamma5: float = 10.0
    gamma6: float = 1.0
    rho: float = 1e-3
    c_v: float = 0.1


# Section 6 fuzzy sets: NM NS Z PS PM, width pi/24, same for theta and theta_dot
CENTRES = np.array([-math.pi / 6, -math.pi / 12, 0.0, math.pi / 12, math.pi / 6])
WIDTH = math.pi / 24
N_RULES = 25


def fuzzy_basis(th, thd):
    """xi of (31): product of per-input normalised Gaussians, rule order theta slowest.
    Each factor is a max-shifted softmax so that large inputs cannot give 0/0."""
    a1 = -((th - CENTRES) / WIDTH) ** 2
    a2 = -((thd - CENTRES) / WIDTH) ** 2
    e1 = np.exp(a1 - a1.max())
    e2 = np.exp(a2 - a2.max())
    return np.outer(e1 / e1.sum(), e2 / e2.sum()).ravel()


class BaselineClosedLoop:
    """Right-hand side X' = F(t, X), X = [x(7), Theta_f_s, Theta_g_s, Theta_f_w, Theta_g_w]."""

    def __init__(self, cfg: BaselineConfig, subsys=None):
        self.cfg = cfg
        self.sub = subsys or lambdify_subsystems()
        # nominal g at the upright rest state (controller's prior), g_s = g_theta + c_v g_v
        _, g_w, _, g_v, _, g_th = self.sub(0.0, 0.0, 0.0, 0.0, *cfg.p_nominal)
        self.gs2 = (g_th + cfg.c_v * g_v) ** 2
        self.gw2 = g_w ** 2
        self.n_fev = 0

    def rhs(self, t, X):
        self.n_fev += 1
        k = self.cfg
        x, y, phi, th, v, w, thd = X[:7]
        n = N_RULES
        A_fs, A_gs, A_fw, A_gw = X[7:7 + n], X[7 + n:7 + 2 * n], X[7 + 2 * n:7 + 3 * n], X[7 + 3 * n:]

        # reference: circle x_d = R cos(wt), y_d = R sin(wt), heading wt + pi/2 (w > 0)
        R, wr = k.radius, k.omega_ref
        u = wr * t
        x_d, y_d = R * math.cos(u), R * math.sin(u)
        phi_d = u + math.copysign(math.pi / 2, wr)
        v_d, w_d, v_d_dot, w_d_dot = R * abs(wr), wr, 0.0, 0.0

        # posture error (19)
        cphi, sphi = math.cos(phi), math.sin(phi)
        dx, dy = x_d - x, y_d - y
        x_e = cphi * dx + sphi * dy
        y_e = -sphi * dx + cphi * dy
        phi_e = phi_d - phi
        c_e, s_e = math.cos(phi_e), math.sin(phi_e)
        # planner (21)
        v_c = v_d * c_e + k.lambda3 * x_e
        w_c = w_d + k.lambda1 * v_d * y_e + k.lambda2 * s_e
        # planner rates: d/dt of (21) along the error dynamics (20), by hand
        x_e_dot = v_d * c_e + w * y_e - v
        y_e_dot = v_d * s_e - w * x_e
        phi_e_dot = w_d - w
        v_c_dot = v_d_dot * c_e - v_d * s_e * phi_e_dot + k.lambda3 * x_e_dot
        w_c_dot = w_d_dot + k.lambda1 * (v_d_dot * y_e + v_d * y_e_dot) + k.lambda2 * c_e * phi_e_dot
        e_v = v - v_c
        e_w = w - w_c

        xi = fuzzy_basis(th, thd)
        # corrected controller: one sliding surface carrying the velocity error
        s = thd + k.c * th + k.c_v * e_v
        f_s = A_fs @ xi
        g_s = A_gs @ xi
        tau_v = g_s / (g_s * g_s + k.rho * self.gs2) * (
            -f_s - k.c * thd + k.c_v * v_c_dot - k.k1 * math.tanh(s) - k.k2 * s)
        f_w = A_fw @ xi
        g_w = A_gw @ xi
        tau_w = g_w / (g_w * g_w + k.rho * self.gw2) * (-f_w + w_c_dot - k.k4 * e_w)
        tau_l, tau_r = (tau_v - tau_w) / 2, (tau_v + tau_w) / 2

        # true plant, (14)-(18) with the lambdified subsystem terms
        fo, go, fv, gv, ft, gt = self.sub(th, v, w, thd, *k.p_true)
        tv, tw = tau_l + tau_r, -tau_l + tau_r
        out = np.empty_like(X)
        out[0] = v * cphi
        out[1] = v * sphi
        out[2] = w
        out[3] = thd
        out[4] = fv + gv * tv
        out[5] = fo + go * tw
        out[6] = ft + gt * tv
        out[7:7 + n] = k.gamma1 * s * xi
        out[7 + n:7 + 2 * n] = (k.gamma2 * self.gs2 * s * tau_v) * xi
        out[7 + 2 * n:7 + 3 * n] = k.gamma5 * e_w * xi
        out[7 + 3 * n:] = (k.gamma6 * self.gw2 * e_w * tau_w) * xi
        return out


def simulate(loop: BaselineClosedLoop, X0, t_end=20.0, dt_out=0.01, rtol=1e-6, atol=1e-8,
             method="RK45"):
    """Integrate on the output grid 0, dt_out, ..., t_end; returns (t, X[n, nx], info)."""
    n = int(round(t_end / dt_out))
    t_eval = np.arange(n + 1) * dt_out
    loop.n_fev = 0
    t0 = time.perf_counter()
    sol = solve_ivp(loop.rhs, (0.0, t_eval[-1]), np.asarray(X0, float), method=method,
                    t_eval=t_eval, rtol=rtol, atol=atol)
    wall = time.perf_counter() - t0
    if not sol.success:
        raise RuntimeError(f"baseline solve_ivp failed: {sol.message}")
    return sol.t, sol.y.T, {"wall_s": wall, "nfev": int(sol.nfev), "message": sol.message}
