"""Energies and Lagrangian, eqs (7)-(11) of Yue et al. (2015).

T_w (7): wheels, spin about the axle plus translation of their centres.
T_c (8): chassis, translation of the axle midpoint, pitch J_c and yaw J_v.
T_p (9): pendulum, a point mass m_p at distance l from the axle.
U  (10): gravity, zero in the upright position.
L  (11): T_w + T_c + T_p - U.

The energies are built from the velocities of ``kinematics`` and keep the
lateral velocity v_lat; ``constrained`` sets v_lat = 0 (the nonholonomic
constraint (2)), which is the form the paper prints.
"""
from functools import lru_cache

import sympy as sp

from . import kinematics as k
from . import symbols as s


def _sq(vec):
    return (vec.T * vec)[0, 0]


# (7) wheels: spin about the axle (rolling rates) + translation of the two centres
T_w = (sp.Rational(1, 2) * s.J_w * (k.theta_l_dot**2 + k.theta_r_dot**2)
       + sp.Rational(1, 2) * s.m_w * (_sq(k.v_wheel_l) + _sq(k.v_wheel_r)))
# (8) chassis: translation of the axle midpoint, pitch about the axle, yaw
T_c = (sp.Rational(1, 2) * s.m_c * _sq(k.v_axle)
       + sp.Rational(1, 2) * s.J_c * s.thetad**2
       + sp.Rational(1, 2) * s.J_v * s.phid**2)
# (9) pendulum point mass
T_p = sp.Rational(1, 2) * s.m_p * _sq(k.v_pend)
# (10) potential energy, zero at theta = 0 (the paper's choice of constant)
U = s.m_p * s.g * (k.p_pend[2].subs(s.theta_f, s.theta) - s.l)

T = T_w + T_c + T_p
#: (11) the Lagrangian in (q, q'), with the lateral velocity still free
L = T - U


@lru_cache(maxsize=None)
def constrained(expr):
    """Body-velocity form of an energy with the constraint v_lat = 0 applied."""
    return sp.simplify(k.in_body_velocities(expr).subs(s.v_lat, 0))


@lru_cache(maxsize=None)
def lagrangian_constrained_in_qd():
    """L with v_lat = 0 substituted *before* differentiation, written in q' the
    way (11) prints it: every translational speed becomes x' cos(phi) + y' sin(phi)."""
    body = k.in_body_velocities(L).subs(s.v_lat, 0)
    return sp.expand(body.subs({s.v: k.v_long_of_qd, s.omega: s.phid}, simultaneous=True))
