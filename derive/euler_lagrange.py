"""Euler-Lagrange equations, eq (12) of Yue et al. (2015).

    d/dt (dL/dq_i') - dL/dq_i = u_i,   q = [x, y, phi, theta]

u_i are the generalised forces of the motor torques, obtained from their
virtual work with the rolling rates of Section 2.3.  Two actuations:

``wheel`` (the paper's B-bar, third row zero)
    each torque acts on its wheel and reacts on nothing modelled:
    dW = tau_l d(theta_l) + tau_r d(theta_r).
``body`` (the stator on the chassis, which pitches with theta)
    each motor turns its wheel *relative to the chassis*; its power is
    tau_i (theta_i' - theta'), so dW = tau_l d(theta_l - theta) + tau_r d(theta_r - theta)
    and the chassis feels the reaction -(tau_l + tau_r).

The wheel angles theta_i and the pitch theta are both rotations about the axle
direction n (to the vehicle's left) with the same sign: rolling forward turns
the wheels by +v/r about n, and tilting forward turns the body by +theta about n.
Yaw is common to wheels and chassis and does not enter the relative rotation.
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


#: wheel spin rates [theta_l', theta_r'] (ground frame, about the axle) in q'
wheel_rates = sp.Matrix([k.theta_l_dot, k.theta_r_dot])

ACTUATIONS = ("wheel", "body")


def motor_rates(actuation):
    """Rates of the angles through which the motor torques do work, in q'."""
    if actuation == "wheel":
        return wheel_rates
    if actuation == "body":
        return wheel_rates - sp.Matrix([s.thetad, s.thetad])   # rotor relative to stator
    raise ValueError(f"actuation = {actuation!r}: expected one of {ACTUATIONS}")


def generalised_forces(actuation):
    """u_i of (12): Q = (d motor_rates / d q')^T tau, from the virtual work of the torques."""
    B_q = motor_rates(actuation).jacobian(s.qd).T  # 4 x 2, independent of q'
    return B_q * s.tau
