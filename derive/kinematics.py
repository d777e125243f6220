"""Kinematics of the WIP vehicle, Section 2.3 of Yue et al. (2015).

Pure rolling (Assumption 1) gives the wheel rates
    theta_r' = v/r + omega d/(2r),   theta_l' = v/r - omega d/(2r)
with v the longitudinal velocity of the axle midpoint and omega = phi'.  The
nonholonomic constraint (2) is that the axle midpoint has no lateral velocity:
    v_lat = -x' sin(phi) + y' cos(phi) = 0.
Here the velocities of every body are obtained by differentiating positions,
*without* imposing v_lat = 0, so that the constraint can be applied either
before or after the Euler-Lagrange differentiation (see ``reduction``).
"""
import sympy as sp

from . import symbols as s

# unit vectors of the body frame: heading t, lateral n (to the vehicle's left), vertical e_z
t_hat = sp.Matrix([sp.cos(s.phi_f), sp.sin(s.phi_f), 0])
n_hat = sp.Matrix([-sp.sin(s.phi_f), sp.cos(s.phi_f), 0])
e_z = sp.Matrix([0, 0, 1])

#: axle midpoint (centre of the chassis) in the ground frame XOY
p_axle = sp.Matrix([s.x_f, s.y_f, 0])
#: wheel centres; with omega > 0 (turning left) the right wheel is outside
p_wheel_l = p_axle + s.d / 2 * n_hat
p_wheel_r = p_axle - s.d / 2 * n_hat
#: pendulum centre of gravity, tilted by theta forward (theta = 0 upright)
p_pend = p_axle + s.l * sp.sin(s.theta_f) * t_hat + s.l * sp.cos(s.theta_f) * e_z


def velocity(pos):
    """Ground-frame velocity of a point, in plain symbols (q, qdot)."""
    return s.to_plain(pos.diff(s.t))


v_axle = velocity(p_axle)
v_wheel_l = velocity(p_wheel_l)
v_wheel_r = velocity(p_wheel_r)
v_pend = velocity(p_pend)

#: longitudinal and lateral velocity of the axle midpoint in terms of q'
v_long_of_qd = s.xd * sp.cos(s.phi) + s.yd * sp.sin(s.phi)
v_lat_of_qd = -s.xd * sp.sin(s.phi) + s.yd * sp.cos(s.phi)

#: wheel spin rates from pure rolling (Section 2.3), in terms of q'
theta_r_dot = v_long_of_qd / s.r + s.phid * s.d / (2 * s.r)
theta_l_dot = v_long_of_qd / s.r - s.phid * s.d / (2 * s.r)

#: q' in terms of the body velocities (v, v_lat, omega, theta'); v_lat = 0 gives eq (13)
qd_of_body = {
    s.xd: s.v * sp.cos(s.phi) - s.v_lat * sp.sin(s.phi),
    s.yd: s.v * sp.sin(s.phi) + s.v_lat * sp.cos(s.phi),
    s.phid: s.omega,
}


def in_body_velocities(expr):
    """Rewrite an expression in q' as one in (v, v_lat, omega, theta')."""
    return sp.simplify(sp.expand(sp.sympify(expr).subs(qd_of_body, simultaneous=True)))
