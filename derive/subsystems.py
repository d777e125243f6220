"""The three subsystems (14)-(18) and the virtual-input form (37) of Yue et al. (2015).

Solved from the derived reduced dynamics (6) by linear algebra, never retyped:

    (14) tau_v = tau_l + tau_r,   (15) tau_omega = -tau_l + tau_r
    (16) omega'  = f_omega + g_omega tau_omega
    (17) v'      = f_v     + g_v     tau_v
    (18) theta'' = f_theta + g_theta tau_v
    (37) theta'' = a_theta(theta, omega) - (m_p l cos(theta)/J_theta) v'   (third row of (6))

``solve_dynamics`` is shared by the derived and the printed matrices, so the
printed plant is assembled by exactly the same code path.
"""
from functools import lru_cache

import sympy as sp

from . import printed as pr
from . import reduction as red
from . import symbols as s

Omega = sp.Symbol("Omega", positive=True)
J_theta = s.J_c + s.m_p * s.l**2
m_v = s.m_p + s.m_c + 2 * s.m_w + 2 * s.J_w / s.r**2


def _nice(e):
    return sp.factor(sp.trigsimp(sp.factor(s.tidy(e))))


def solve_dynamics(M, V, G, B):
    """z' = M^-1 (B tau - V z - G) with tau written through (tau_v, tau_omega)."""
    rhs = B * s.tau - V * s.z - G
    zdot = M.LUsolve(rhs)
    tau_of_vw = {s.tau_l: (s.tau_v - s.tau_w) / 2, s.tau_r: (s.tau_v + s.tau_w) / 2}
    return zdot.subs(tau_of_vw, simultaneous=True).applyfunc(lambda e: sp.factor(sp.cancel(e)))


def split_affine(zdot):
    """(f, g) pairs of (16)-(18): f at zero input, g the input coefficient."""
    v_dot, w_dot, th_dd = zdot
    zero = {s.tau_v: 0, s.tau_w: 0}
    return {
        "f_omega": _nice(w_dot.subs(zero)), "g_omega": _nice(sp.diff(w_dot, s.tau_w)),
        "f_v": _nice(v_dot.subs(zero)), "g_v": _nice(sp.diff(v_dot, s.tau_v)),
        "f_theta": _nice(th_dd.subs(zero)), "g_theta": _nice(sp.diff(th_dd, s.tau_v)),
        # cross terms must vanish: tau_v does not drive omega, tau_omega not v or theta
        "_cross": [sp.simplify(sp.diff(w_dot, s.tau_v)), sp.simplify(sp.diff(v_dot, s.tau_w)),
                   sp.simplify(sp.diff(th_dd, s.tau_w))],
    }


def derived_subsystems(actuation="wheel"):
    """(16)-(18) of the derived model for ``actuation`` (cached: ``derived_subsystems()`` and
    ``derived_subsystems("wheel")`` are one computation)."""
    return _derived_subsystems(actuation)


@lru_cache(maxsize=None)
def _derived_subsystems(actuation):
    M, V, G, B, _, _ = red.reduced_matrices(actuation)
    out = split_affine(solve_dynamics(M, V, G, B))
    if any(c != 0 for c in out.pop("_cross")):
        raise ArithmeticError("tau_v and tau_omega do not decouple as (16)-(18) assume")
    return out


@lru_cache(maxsize=None)
def _printed_split():
    return split_affine(solve_dynamics(pr.M, pr.V, pr.G, pr.B))


def printed_subsystems():
    """(16)-(18) solved from the paper's own printed M-bar, V_m, G-bar, B-bar (a new dict
    each call, computed once)."""
    return {k: v for k, v in _printed_split().items() if k != "_cross"}


@lru_cache(maxsize=None)
def virtual_input_form():
    """(37): theta'' solved from the third row of (6) with v' kept as an input."""
    M, V, G, B, _, _ = red.reduced_matrices()
    row = (M[2, :] * s.zd + V[2, :] * s.z + G[2, :] - B[2, :] * s.tau)[0, 0]
    sol = sp.solve(row, s.thetadd)[0]
    return sp.expand(sp.trigsimp(sol))


def in_Omega(expr):
    """Rewrite an expression so that the paper's Omega = m_v J_theta - m_p^2 l^2 cos^2(theta) shows."""
    Om = sp.expand(m_v * J_theta - s.m_p**2 * s.l**2 * sp.cos(s.theta) ** 2)
    num, den = sp.fraction(sp.factor(expr))
    return num, sp.factor(den), sp.simplify(sp.expand(den * s.r**2) - sp.expand(Om * s.r**2))
