"""Symbols of Yue et al. (2015), Table 1 and Section 2.3.

Generalised coordinates q = [x, y, phi, theta] (eq (1)), their rates, the
reduced velocities z = [v, omega, theta_dot] (eq (13)), and the physical
parameters.  Every other module in ``derive/`` takes its symbols from here.
"""
import sympy as sp

# ---- time and generalised coordinates, eq (1): q = [x, y, phi, theta]
t = sp.Symbol("t", real=True)
x_f, y_f, phi_f, theta_f = (sp.Function(n, real=True)(t) for n in ("x", "y", "phi", "theta"))
q_f = sp.Matrix([x_f, y_f, phi_f, theta_f])
qd_f = q_f.diff(t)
qdd_f = qd_f.diff(t)

# plain symbols for the same quantities (used after differentiation)
x, y, phi, theta = sp.symbols("x y phi theta", real=True)
xd, yd, phid, thetad = sp.symbols("xdot ydot phidot thetadot", real=True)
xdd, ydd, phidd, thetadd = sp.symbols("xddot yddot phiddot thetaddot", real=True)
q = sp.Matrix([x, y, phi, theta])
qd = sp.Matrix([xd, yd, phid, thetad])
qdd = sp.Matrix([xdd, ydd, phidd, thetadd])

# ---- reduced velocities, eq (13): z = [v, omega, theta_dot] (order of M-bar's rows)
v, omega = sp.symbols("v omega", real=True)
vdot, omegadot = sp.symbols("vdot omegadot", real=True)
z = sp.Matrix([v, omega, thetad])
zd = sp.Matrix([vdot, omegadot, thetadd])

# lateral velocity of the axle midpoint; zero under the nonholonomic constraint (2)
v_lat = sp.Symbol("v_lat", real=True)

# ---- inputs: wheel torques, u = [tau_l, tau_r]
tau_l, tau_r = sp.symbols("tau_l tau_r", real=True)
tau = sp.Matrix([tau_l, tau_r])
tau_v, tau_w = sp.symbols("tau_v tau_omega", real=True)  # eqs (14), (15)

# ---- physical parameters (Table 1).  J_v is the paper's yaw inertia of chassis
# and pendulum; the exported parameter vector carries J_phi instead (see params).
m_p, m_c, m_w, J_w, J_c, J_v, r, l, d, g = sp.symbols(
    "m_p m_c m_w J_w J_c J_v r l d g", positive=True
)
J_phi = sp.Symbol("J_phi", positive=True)

#: Parameter vector p of every exported function, in this order.
P = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]
#: Names of P, identical to ``wipcas.params.PARAM_NAMES``.
P_NAMES = [str(s) for s in P]

#: State x = [x, y, phi, theta, v, omega, theta_dot] of every exported function.
X = [x, y, phi, theta, v, omega, thetad]
X_NAMES = ["x", "y", "phi", "theta", "v", "omega", "theta_dot"]
U_NAMES = ["tau_l", "tau_r"]

#: J_v expressed through the lumped J_phi = J_v + (m_w + J_w/r^2) d^2/2 (after (18)).
J_v_of_J_phi = J_phi - sp.Rational(1, 2) * (m_w + J_w / r**2) * d**2


def to_plain(expr):
    """Replace q(t) and its derivatives by plain symbols (q, qdot, qddot)."""
    rep = {}
    for fq, dq, ddq, sq, sdq, sddq in zip(q_f, qd_f, qdd_f, q, qd, qdd):
        rep[ddq] = sddq
        rep[dq] = sdq
    out = sp.sympify(expr).subs(rep)
    return out.subs(dict(zip(q_f, q)))


def _reduce_sin_powers(e, angle):
    """sin(a)^n -> sin(a)^(n mod 2) (1 - cos(a)^2)^(n div 2)."""
    sa, ca = sp.sin(angle), sp.cos(angle)
    return e.replace(
        lambda a: a.is_Pow and a.base == sa and a.exp.is_Integer and a.exp >= 2,
        lambda a: sa ** (int(a.exp) % 2) * (1 - ca**2) ** (int(a.exp) // 2),
    )


def tidy(expr):
    """Canonical polynomial form in sin/cos of phi and theta: expand products and
    multiple angles, replace every sin^2 by 1 - cos^2, and expand again.  Two
    expressions are identical iff their tidy forms are (for polynomials in sin, cos)."""
    e = sp.expand(sp.expand_trig(sp.sympify(expr)))
    for angle in (phi, theta):
        e = sp.expand(_reduce_sin_powers(e, angle))
    return e


# ---- Sections 3-5: planner and adaptive fuzzy control (used by derive/control.py)
# posture errors (19) and velocities of the reference / the planner (21)
x_e, y_e, phi_e = sp.symbols("x_e y_e phi_e", real=True)
x_d, y_d, phi_d = sp.symbols("x_d y_d phi_d", real=True)
v_d, omega_d = sp.symbols("v_d omega_d", real=True)
v_c, omega_c = sp.symbols("v_c omega_c", real=True)
vdot_c, omegadot_c = sp.symbols("vdot_c omegadot_c", real=True)
lambda1, lambda2, lambda3 = sp.symbols("lambda1 lambda2 lambda3", positive=True)
#: the lambda of (47), which the paper never defines
lam47 = sp.Symbol("lambda", real=True)

# design gains of (38), (43)-(72)
c_s = sp.Symbol("c", positive=True)
k1, k2, k3, k4 = sp.symbols("k1 k2 k3 k4", positive=True)
gamma1, gamma2, gamma3, gamma4, gamma5, gamma6 = sp.symbols("gamma1:7", positive=True)
rho = sp.Symbol("rho", positive=True)

#: number of fuzzy basis functions in the symbolic checks; every identity checked is a
#: sum over the components, so any size gives the same verdict
N_BASIS = 3
xi = sp.Matrix(sp.symbols(f"xi1:{N_BASIS + 1}", real=True))
eta = sp.Matrix(sp.symbols(f"eta1:{N_BASIS + 1}", real=True))
#: Theta-hat (estimates), Theta* (optimal, (39)-(40)), and the rates of Theta-hat
Th_f = sp.Matrix(sp.symbols(f"Thf1:{N_BASIS + 1}", real=True))
Th_g = sp.Matrix(sp.symbols(f"Thg1:{N_BASIS + 1}", real=True))
Th_fs = sp.Matrix(sp.symbols(f"Thfs1:{N_BASIS + 1}", real=True))
Th_gs = sp.Matrix(sp.symbols(f"Thgs1:{N_BASIS + 1}", real=True))
dTh_f = sp.Matrix(sp.symbols(f"dThf1:{N_BASIS + 1}", real=True))
dTh_g = sp.Matrix(sp.symbols(f"dThg1:{N_BASIS + 1}", real=True))
#: minimum approximation errors (41)-(42), (52)-(53), (64)-(65)
eps_f, eps_g = sp.symbols("epsilon_f epsilon_g", real=True)
#: a subsystem's error (s, e_v or e_omega), its rate, and its control input (u_theta, u_v, tau_omega)
err, err_dot, u_in = sp.symbols("e edot u", real=True)
s_surf, e_v, e_w = sp.symbols("s e_v e_omega", real=True)
