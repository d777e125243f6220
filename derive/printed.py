"""The closed forms *as printed* in Yue et al. (2015), transcribed once.

Each entry is keyed by the item name used in the report and carries the
equation number as the paper prints it.  Nothing here is derived: these are the
claims that ``checks`` tests against the derivation.  phi' is written omega and
the paper's J_phi, m_v, J_theta and Omega are expanded from their printed
definitions (Section 2.3, after (18)).
"""
import sympy as sp

from . import symbols as s

sin, cos = sp.sin, sp.cos
th, thd, w, v = s.theta, s.thetad, s.omega, s.v
m_p, m_c, m_w, J_w, J_c, J_v, r, l, d, g, J_phi = (
    s.m_p, s.m_c, s.m_w, s.J_w, s.J_c, s.J_v, s.r, s.l, s.d, s.g, s.J_phi)
half = sp.Rational(1, 2)

# ---- definitions printed after (13) and after (18)
J_phi_def = J_v + half * (m_w + J_w / r**2) * d**2          # Section 2.3
m_v = m_p + m_c + 2 * m_w + 2 * J_w / r**2                   # Section 2.3
J_theta = J_c + m_p * l**2                                   # after (18)
Omega = m_v * J_theta - m_p**2 * l**2 * cos(th) ** 2         # after (18)

# ---- energies (7)-(11), in body velocities with the constraint applied
T_w = J_w * (v / r) ** 2 + m_w * v**2 + sp.Rational(1, 4) * (m_w + J_w / r**2) * d**2 * w**2   # (7)
T_c = half * m_c * v**2 + half * J_c * thd**2 + half * J_v * w**2                           # (8)
T_p = (half * m_p * (v + l * thd * cos(th)) ** 2 + half * m_p * (-l * thd * sin(th)) ** 2
       + half * m_p * (l * sin(th)) ** 2 * w**2)                                             # (9)
U = -m_p * g * l * (1 - cos(th))                                                             # (10)
_vq = s.xd * cos(s.phi) + s.yd * sin(s.phi)
L_qd = (half * J_c * thd**2 + half * m_p * (_vq + l * thd * cos(th)) ** 2
        + half * (m_c + 2 * m_w + 2 * J_w / r**2) * _vq**2
        + sp.Rational(1, 4) * (m_w + J_w / r**2) * d**2 * s.phid**2
        + half * m_p * l**2 * (thd**2 + s.phid**2) * sin(th) ** 2
        + half * J_v * s.phid**2 + m_p * g * l * (1 - cos(th)))                              # (11)

# ---- (13)
S = sp.Matrix([[cos(s.phi), 0, 0], [sin(s.phi), 0, 0], [0, 1, 0], [0, 0, 1]])
z_text_order = ["omega", "v", "theta_dot"]   # the text after (12): z = [omega v theta']^T

# ---- reduced matrices, Section 2.3 (rows/columns in the order [v, omega, theta'])
M = sp.Matrix([
    [m_v, 0, m_p * l * cos(th)],
    [0, J_phi + m_p * l**2 * sin(th) ** 2, 0],
    [m_p * l * cos(th), 0, J_c + m_p * l**2],
])
B = sp.Matrix([[1, 1], [-d, d], [0, 0]]) / r
V = sp.Matrix([
    [0, 0, -m_p * l * thd * sin(th)],
    [0, -half * m_p * l**2 * thd * sin(2 * th), -half * m_p * l**2 * w * sin(2 * th)],
    [0, -half * m_p * l**2 * w * sin(2 * th), 0],
])
G = sp.Matrix([0, 0, -m_p * g * l * sin(th)])

# ---- subsystems (16)-(18)
_Jw = J_phi + m_p * l**2 * sin(th) ** 2
f_omega = -m_p * l**2 * w * thd * sin(2 * th) / _Jw                                        # (16)
g_omega = d / (r * _Jw)                                                                    # (16)
f_v = (J_theta * m_p * l * thd**2 * sin(th) - m_p**2 * l**3 * w**2 * sin(th) * cos(th) ** 2
       - m_p**2 * l**2 * g * sin(th) * cos(th)) / Omega                                    # (17)
g_v = J_theta / (Omega * r)                                                                # (17)
f_theta = (2 * m_v * m_p * g * l * sin(th) + m_v * m_p * l**2 * w**2 * sin(2 * th)
           - m_p**2 * l**2 * thd**2 * sin(2 * th)) / (2 * Omega)                           # (18)
g_theta = -m_p * l * cos(th) / (Omega * r)                                                 # (18)
# ---- (37): theta'' with v' as the virtual input
eq37 = (m_p * l**2 / (2 * J_theta) * w**2 * sin(2 * th) + m_p * g * l / J_theta * sin(th)
        - m_p * l * cos(th) / J_theta * s.vdot)

#: Section 6 numerical values (those printed; J_c and g are not given)
SECTION6 = {"m_p": 3.0, "m_c": 5.0, "m_w": 1.0, "d": 1.0, "r": 0.5, "l": 1.0,
            "J_w": 1.5, "J_phi": 1.5}
