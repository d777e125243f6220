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


# ================================================================ Sections 2.4-5
# Transcribed with the symbols of symbols.py.  Vectors Theta are N_BASIS long; the
# paper's Theta-tilde is defined after (42) as Theta-hat - Theta*.
def _dot(a, b):
    return (a.T * b)[0, 0]


th_dd = s.thetadd
Thf, Thg, Thfs, Thgs, dThf, dThg = s.Th_f, s.Th_g, s.Th_fs, s.Th_gs, s.dTh_f, s.dTh_g
Thf_t, Thg_t = Thf - Thfs, Thg - Thgs                     # tilde, after (42), (53), (65)
xi, eta, ef, eg, u = s.xi, s.eta, s.eps_f, s.eps_g, s.u_in
sgn = sp.sign

# ---- (14), (15)
tau_v_def = s.tau_l + s.tau_r                                                          # (14)
tau_w_def = -s.tau_l + s.tau_r                                                         # (15)

# ---- Section 3: (20) posture error dynamics, (21) planner, (22)-(24) Lyapunov
xe, ye, pe, vd, wd = s.x_e, s.y_e, s.phi_e, s.v_d, s.omega_d
eq20 = sp.Matrix([vd * cos(pe) + w * ye - v, vd * sin(pe) - w * xe, wd - w])           # (20)
eq21 = sp.Matrix([vd * cos(pe) + s.lambda3 * xe,
                  wd + s.lambda1 * vd * ye + s.lambda2 * sin(pe)])                      # (21)
V1 = xe**2 / 2 + ye**2 / 2 + (1 - cos(pe)) / s.lambda1                                 # (22)
eq23 = (xe * (vd * cos(pe) + w * ye - v) + ye * (vd * sin(pe) + w * xe)
        + (wd - w) * sin(pe) / s.lambda1)                                              # (23), 2nd line
eq24 = -s.lambda3 * xe**2 - s.lambda2 / s.lambda1 * sin(pe) ** 2                       # (24)

# ---- Section 4: (26) ideal law, (27) error equation, (32) certainty-equivalence law (n = 3)
f_gen, g_gen, fh_gen, gh_gen, ym3 = sp.symbols("f g fhat ghat ym3", real=True)
e_gen = sp.Matrix(sp.symbols("e0:3", real=True))          # [e, e', e'']
kbar = sp.Matrix(sp.symbols("kbar1:4", positive=True))     # [kbar_1, kbar_2, kbar_3]
k_vec = sp.Matrix([kbar[2], kbar[1], kbar[0]])             # k = [kbar_n, ..., kbar_1]
eq26 = (-f_gen + ym3 + _dot(k_vec, e_gen)) / g_gen                                     # (26)
e3 = sp.Symbol("e3", real=True)                                                        # e^(3)
eq27 = e3 + kbar[0] * e_gen[2] + kbar[1] * e_gen[1] + kbar[2] * e_gen[0]                # (27), = 0
eq32 = (-fh_gen + ym3 + _dot(k_vec, e_gen)) / gh_gen                                   # (32)
Upsilon1, Upsilon2, Xi = sp.symbols("Upsilon1 Upsilon2 Xi", real=True)
eq35 = -Upsilon1 * Xi * xi                                                             # (35)
eq36 = -Upsilon2 * Xi * eta * u                                                        # (36), printed twice

# ---- Section 5.1, theta-subsystem: (38), (43)-(48)
sv = s.s_surf
eq38 = thd + s.c_s * th                                                                # (38)
eq43 = (-_dot(Thf, xi) + s.c_s * thd - s.k1 * sgn(sv) - s.k2 * sv) / _dot(Thg, eta)    # (43)
eq44 = s.gamma1 * sv * xi                                                              # (44)
eq45 = s.gamma2 * sv * eta * u                                                         # (45), printed twice
V2 = (sv**2 / 2 + _dot(Thf - Thfs, Thf - Thfs) / (2 * s.gamma1)
      + _dot(Thg - Thgs, Thg - Thgs) / (2 * s.gamma2))                                 # (46)
_ad2 = _dot(Thf_t, dThf) / s.gamma1 + _dot(Thg_t, dThg) / s.gamma2
eq47 = [  # the four lines of (47); s' is written err_dot in the first
    sv * s.err_dot + _ad2,
    sv * (_dot(Thfs, xi) + ef + _dot(Thgs, eta) * u + eg * u - s.lam47 * thd) + _ad2,
    sv * (_dot(Thf - Thf_t, xi) + _dot(Thg - Thg_t, eta) * u + ef + eg * u - s.lam47 * thd) + _ad2,
    (sv * (_dot(Thf, xi) + _dot(Thg, eta) * u - s.lam47 * thd + ef + eg * u)
     - sv * _dot(Thf_t, xi) - _dot(Thg_t, eta) * u + _ad2),
]
eq48 = -s.k1 * sp.Abs(sv) - s.k2 * sv**2 + sv * ef + sv * eg * u                       # (48)

# ---- Section 5.2, v-subsystem: (49), (54)-(59)
_wc = s.e_w + s.omega_c
eq49_f = (J_theta * m_p * l * thd**2 * sin(th) - m_p**2 * l**3 * _wc**2 * sin(th) * cos(th) ** 2
          - m_p**2 * l**2 * g * sin(th) * cos(th)) / Omega                             # (49), f part
eq49 = eq49_f - s.vdot_c + J_theta / (Omega * r) * u                                   # (49), u = u_v
ev = s.e_v
eq54 = (_dot(Thf, xi) - s.k3 * ev) / _dot(Thg, eta)                                    # (54)
eq55 = s.gamma3 * ev * xi                                                              # (55)
eq56 = s.gamma4 * ev * eta * u                                                         # (56)
V3 = (ev**2 / 2 + _dot(Thf - Thfs, Thf - Thfs) / (2 * s.gamma3)
      + _dot(Thg - Thgs, Thg - Thgs) / (2 * s.gamma4))                                 # (57)
_ad3 = _dot(Thf_t, dThf) / s.gamma3 + _dot(Thg_t, dThg) / s.gamma4
f_v_sym, g_v_sym = sp.symbols("f_v g_v", real=True)
eq58 = [  # lines 1, 2, 4 and 5 of (58) (line 3 renames the last term Theta_g-omega: a typo)
    ev * s.err_dot + _ad3,
    ev * (f_v_sym + g_v_sym * u) + _ad3,
    ev * (_dot(Thf - Thf_t, xi) + ef + _dot(Thg - Thg_t, eta) * u + eg * u) + _ad3,
    (ev * (_dot(Thf, xi) + _dot(Thg, eta) * u + ef + eg * u) - ev * _dot(Thf_t, xi)
     - ev * _dot(Thg, eta) * u + _ad3),
]
eq59 = -s.k3 * ev**2 + ev * ef + ev * eg * u                                           # (59)

# ---- Section 5.3, omega-subsystem: (61), (66)-(71)
ew = s.e_w
_Jw5 = J_phi + m_p * l**2 * sin(th) ** 2
eq61 = (-m_p * l**2 * thd * sin(2 * th) / _Jw5 * (ew + s.omega_c) - s.omegadot_c
        + d / (r * _Jw5) * u)                                                          # (61), u = tau_omega
eq66 = (_dot(Thf, xi) - s.k4 * ew) / _dot(Thg, eta)                                    # (66)
eq67 = s.gamma5 * ew * xi                                                              # (67)
eq68 = s.gamma6 * ew * eta * u                                                         # (68), printed twice
V4 = (ew**2 / 2 + _dot(Thf - Thfs, Thf - Thfs) / (2 * s.gamma5)
      + _dot(Thg - Thgs, Thg - Thgs) / (2 * s.gamma6))                                 # (69)
_ad4 = _dot(Thf_t, dThf) / s.gamma5 + _dot(Thg_t, dThg) / s.gamma6
f_w_sym, g_w_sym = sp.symbols("f_omega g_omega", real=True)
eq70 = [
    ew * s.err_dot + _ad4,
    ew * (f_w_sym + g_w_sym * u) + _ad4,
    ew * (_dot(Thf - Thf_t, xi) + ef + _dot(Thg - Thg_t, eta) * u + eg * u) + _ad4,
    (ew * (_dot(Thf, xi) + _dot(Thg, eta) * u + ef + eg * u) - ew * _dot(Thf_t, xi)
     - ew * _dot(Thg, eta) * u + _ad4),
]
eq71 = -s.k4 * ew**2 + ew * ef + ew * eg * u                                           # (71)

# ---- (72): the regularised inverse of g-hat
ghat72 = sp.Symbol("ghat", real=True)
eq72 = ghat72 / (ghat72**2 + s.rho)                                                    # (72)
