"""Euler-Lagrange equations, eq (12) of Yue et al. (2015).

    d/dt (dL/dq_i') - dL/dq_i = u_i,   q = [x, y, phi, theta]

u_i are the generalised forces of the wheel torques, obtained from their
virtual work  dW = tau_l d(theta_l) + tau_r d(theta_r)  with the rolling
rates of Section 2.3 (the torques act on the wheels; the paper's B-bar has no
reaction on the pendulum, and this model follows it).
"""
import sympy as sp

from . import kinematics as k
from . import symbols as s


def _to_functions(expr):
    rep = dict(zip(s.qd, s.qd_f))
    rep.update(dict(zip(s.q, s.q_f)))
    return sp.sympify(expr).subs(rep, simultaneous=True)


def euler_lagrange(L):
    """Left-hand sides of (12), a 4-vector in plain symbols (q, q', q'')."""
    Lf = _to_functions(L)
    rows = []
    for qi, qdi in zip(s.q_f, s.qd_f):
        rows.append(sp.diff(Lf, qdi).diff(s.t) - sp.diff(Lf, qi))
    return sp.Matrix([s.to_plain(e) for e in rows])


#: generalised forces u_i of (12): Q = (d theta_w' / d q')^T tau
wheel_rates = sp.Matrix([k.theta_l_dot, k.theta_r_dot])
B_q = wheel_rates.jacobian(s.qd).T  # 4 x 2, independent of q'
Q = B_q * s.tau
