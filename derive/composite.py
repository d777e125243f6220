"""Linearised analysis of the composite law (60) of Yue et al. (2015), Remark 2.

With the exact f and g in place of the fuzzy estimates and the certainty-
equivalence signs, u_theta = (-f_theta - c theta' - k s)/g_theta (43),
u_v = (-f_v + v_c' - k3 e_v)/g_v (54) and tau_v = u_theta + u_v (60) are
linearised at the upright rest state (omega = 0, v_c = 0, tanh(s) ~ s, so
k = k1 + k2).  Remark 2 claims that tau_v then stabilises the whole system.
The corrected design replaces the two surfaces by one, s = theta' + c theta +
c_v e_v, driven by tau_v alone.  Both characteristic polynomials are computed
here from the derived subsystems (16)-(18).
"""
import sympy as sp

from .record import AGREES, DESIGN, DIFFERS, Record

from . import subsystems as sub
from . import symbols as s

lam = sp.Symbol("lambda")
c, k, k3, c_v = sp.symbols("c k k3 c_v", positive=True)
_th, _thd, _v = sp.symbols("theta_ thetadot_ v_", real=True)


A1, A2, G_T, G_V = sp.symbols("A1 A2 G_T G_V", real=True)


def _linear_terms():
    """A1 = df_theta/dtheta, A2 = df_v/dtheta, G_T = g_theta, G_V = g_v at rest, from (16)-(18)."""
    d = sub.derived_subsystems()
    rest = {s.theta: 0, s.thetad: 0, s.omega: 0, s.v: 0}
    return {A1: sp.factor(sp.diff(d["f_theta"], s.theta).subs(rest)),
            A2: sp.factor(sp.diff(d["f_v"], s.theta).subs(rest)),
            G_T: sp.factor(d["g_theta"].subs(rest)),
            G_V: sp.factor(d["g_v"].subs(rest))}


def _charpoly(tau):
    f = sp.Matrix([_thd, A1 * _th + G_T * tau, A2 * _th + G_V * tau])
    J = f.jacobian([_th, _thd, _v])
    return [sp.factor(cf) for cf in sp.Poly(sp.expand((lam * sp.eye(3) - J).det()), lam).all_coeffs()]


def composite_printed():
    s_ = _thd + c * _th
    tau = (-A1 * _th - c * _thd - k * s_) / G_T + (-A2 * _th - k3 * _v) / G_V
    return _charpoly(tau)


def single_surface():
    s_ = _thd + c * _th + c_v * _v
    tau = (-(A1 + c_v * A2) * _th - c * _thd - k * s_) / (G_T + c_v * G_V)
    return _charpoly(tau)


def records():
    lin = _linear_terms()
    coeffs = composite_printed()
    const = sp.factor(sp.simplify(coeffs[-1].subs(lin)))
    unstable = bool((-const).is_positive)
    defs = ", ".join(f"{k_} = {sp.sstr(v_)}" for k_, v_ in lin.items())
    out = [Record(
        "composite law tau_v = u_theta + u_v, linearised", "(60), Remark 2",
        "tau_v = u_theta + u_v stabilises the whole underactuated system",
        f"characteristic polynomial coefficients [lambda^3 .. lambda^0] = {sp.sstr(coeffs)}",
        DIFFERS if unstable else AGREES,
        "Exact f and g, certainty-equivalence signs, linearised at rest (tanh(s) ~ s, k = k1 + k2), "
        f"with {defs}.  The constant coefficient is {sp.sstr(const)}, negative for every positive gain, "
        "so the polynomial has a root with positive real part: the composite law is unstable "
        "(the non-minimum-phase zero dynamics of the WIP).")]
    qc = single_surface()
    qc_sub = [sp.factor(sp.simplify(cf.subs(lin))) for cf in qc]
    out.append(Record(
        "single sliding surface s = theta' + c theta + c_v e_v, linearised",
        "corrected controller (replaces (38) with (60))",
        "(not in the paper)",
        f"characteristic polynomial coefficients [lambda^3 .. lambda^0] = {sp.sstr(qc_sub)}",
        DESIGN,
        "The surface of the corrected controller.  With c_v < m_p l / J_theta every coefficient is "
        "positive when c_v k J_theta < (c + k) m_p l, and Routh-Hurwitz adds a2 a1 > a0; the corrected "
        "gains on the paper vehicle satisfy both (tests/test_composite.py)."))
    out += records_adaptive(lin)
    return out


# ------------------------------------------------------------------ issue 20, A2
#: Gamma1 = gamma1 |xi(0)|^2, Gamma3 = gamma3 |xi(0)|^2, Gamma5 = gamma5 |xi(0)|^2: near rest the
#: basis is xi(0), so f-hat = Theta_f^T xi(0) =: F with F' = gamma |xi(0)|^2 e (44), (55), (67)
Gamma1, Gamma3, Gamma5 = sp.symbols("Gamma1 Gamma3 Gamma5", positive=True)
#: the law's g-hat at rest (Theta_g adaptation is a product e u: second order, it drops out)
Gh_W = sp.Symbol("Ghat_W", real=True)
G_W = sp.Symbol("G_W", positive=True)
_dv, _xe, _D, _ye, _pe, _w, _Fw = sp.symbols("dv_ x_e_ D_ y_e_ phi_e_ omega_ F_omega_", real=True)

#: the example of issue 20 (a Hurwitz printed longitudinal loop), Gammas already times |xi(0)|^2
HURWITZ_EXAMPLE = {c: 3.2, k: 12.0, k3: 0.012, Gamma1: 48.0, Gamma3: 34.0, s.lambda3: 0.69}


def _coeffs(f, X):
    J = f.jacobian(X)
    return [sp.factor(cf) for cf in
            sp.Poly(sp.expand((lam * sp.eye(len(X)) - J).det()), lam).all_coeffs()]


def printed_longitudinal_adaptive():
    """The printed (43), (54), (60) with the f-hat adaptation (44), (55) linearised, on a straight
    line at speed v_d (phi_e = 0, omega = 0): states theta, theta', dv = v - v_d, x_e and
    D = F_v/Ghat_V - F_theta/Ghat_T, the only combination of the two estimates the torque sees
    (the other is a pure integrator driven by s and e_v: a zero root, dropped).  The planner (21)
    gives v_c = v_d + lambda3 x_e, x_e' = -dv; e_v = dv - lambda3 x_e, s = theta' + c theta.
    Returns the coefficients [lambda^5 .. lambda^0] with the law's g-hat equal to the plant's."""
    s_ = _thd + c * _th
    e_v = _dv - s.lambda3 * _xe
    # (43) printed: (-f-hat + c theta' - k s)/g-hat; (54) printed: (+f-hat - k3 e_v)/g-hat
    tau = (c * _thd - k * s_) / G_T - k3 * e_v / G_V + _D
    f = sp.Matrix([_thd, A1 * _th + G_T * tau, A2 * _th + G_V * tau, -_dv,
                   Gamma3 * e_v / G_V - Gamma1 * s_ / G_T])
    return _coeffs(f, [_th, _thd, _dv, _xe, _D])


def printed_yaw():
    """The printed yaw law (66) with (67) and the planner (21) on a straight line at speed v_d,
    linearised (theta = 0, so omega' = G_W tau_omega): states y_e, phi_e, omega, F_omega.
    y_e' = v_d phi_e, phi_e' = -omega (20); omega_c = lambda1 v_d y_e + lambda2 phi_e (21);
    tau_omega = (F_omega - k4 e_omega)/Ghat_W (66), F_omega' = Gamma5 e_omega (67)."""
    e_w = _w - (s.lambda1 * s.v_d * _ye + s.lambda2 * _pe)
    tau_w = (_Fw - s.k4 * e_w) / Gh_W
    f = sp.Matrix([s.v_d * _pe, -_w, G_W * tau_w, Gamma5 * e_w])
    return _coeffs(f, [_ye, _pe, _w, _Fw])


def _hurwitz(coeffs):
    import numpy as np
    return bool(np.max(np.roots([float(x) for x in coeffs]).real) < 0)


def records_adaptive(lin):
    """Issue 20, A2: what the linearised argument says once f-hat adapts."""
    coeffs = [sp.factor(sp.simplify(cf.subs(lin))) for cf in printed_longitudinal_adaptive()]
    raw = printed_longitudinal_adaptive()
    const_raw = raw[-1]
    const = coeffs[-1]
    positive = bool(const.is_positive)
    # the example: paper vehicle (Section 6, J_c and g as MODEL_NOTES), gains of issue 20
    from . import printed as pr
    p6 = {getattr(s, n): v for n, v in pr.SECTION6.items() if hasattr(s, n)}
    p6.setdefault(s.J_c, pr.SECTION6["m_c"] * pr.SECTION6["r"] ** 2 / 2)
    p6.setdefault(s.g, 9.81)
    ex = [sp.N(cf.subs(p6).subs(HURWITZ_EXAMPLE), 12) for cf in coeffs]
    hurwitz = _hurwitz(ex)
    import numpy as np
    slowest = float(np.max(np.roots([float(x) for x in ex]).real))
    xi0 = sp.Rational(867, 1000)   # |xi(0)|^2 of Section 6's fuzzy basis (wipcas.design.tune)
    sec6 = {c: 2, k: 6, k3: 2, Gamma1: 10 * xi0, Gamma3: 10 * xi0, s.lambda3: 2}
    paper_ok = _hurwitz([sp.N(cf.subs(p6).subs(sec6), 12) for cf in coeffs])
    gains = ", ".join(f"{sp.sstr(k_)} = {v_:g}" for k_, v_ in HURWITZ_EXAMPLE.items())
    out = [Record(
        "composite law (60) with the f-hat adaptation (44), (55), linearised on a line",
        "(60), (44), (55), Remark 2",
        "tau_v = u_theta + u_v stabilises the longitudinal (theta, v) loop with Section 6's gains",
        f"characteristic polynomial [lambda^5 .. lambda^0] = {sp.sstr(raw)}",
        AGREES if paper_ok else DIFFERS,
        "The record 'composite law tau_v = u_theta + u_v, linearised' holds as worded (exact f and g, "
        "certainty-equivalence signs, no adaptation).  With the printed signs of (43), (54) and the "
        "f-hat adaptation linearised as the loop runs (near rest xi = xi(0), so f-hat = F with "
        "F' = gamma |xi(0)|^2 e: Gamma1 = gamma1 |xi(0)|^2 on s, Gamma3 = gamma3 |xi(0)|^2 on e_v), on a "
        "straight line with the planner's lambda3 x_e, the torque sees only D = F_v/G_V - F_theta/G_T "
        "(the other combination is a pure integrator, a zero root, dropped).  The constant coefficient "
        f"is {sp.sstr(const_raw)}, which with A1 G_V - A2 G_T = {sp.sstr(sp.factor(sp.simplify((A1 * G_V - A2 * G_T).subs(lin))))} "
        f"is {'positive' if positive else 'NOT positive'} for every positive gain (without the position "
        "loop, e_v = dv, it is Gamma3 (A1 G_V - A2 G_T)/G_V).  So the sign argument no longer excludes "
        f"stability: on the paper vehicle with {gains} the polynomial is "
        + (f"Hurwitz (slowest root real part {slowest:.3f} 1/s)" if hurwitz else "NOT Hurwitz")
        + f"; with Section 6's gains (c = 2, k = 6, k3 = 2, Gamma = 10 |xi(0)|^2, lambda3 = 2) it is "
        + ("Hurwitz" if paper_ok else "not Hurwitz")
        + ".  Remark 2 gives no gain condition; the longitudinal loop is stable only for some gains "
        "(tests/test_composite.py), and the whole loop is not (record 'printed yaw law').")]
    yaw = printed_yaw()
    yconst = yaw[-1]
    vpos = sp.Symbol("v_d", positive=True)
    neg = bool((-(yconst.subs({Gh_W: G_W, s.v_d: vpos}))).is_positive)
    out.append(Record(
        "printed yaw law (66) with (67) and the planner (21), linearised on a line",
        "(66)-(67), (21), (71)",
        "V4' <= 0 (71): the yaw loop converges",
        f"characteristic polynomial [lambda^4 .. lambda^0] = {sp.sstr(yaw)}",
        DIFFERS if neg else AGREES,
        "Linearised at theta = 0 on a straight line at speed v_d (omega' = G_W tau_omega, y_e' = v_d phi_e, "
        "phi_e' = -omega), with the printed +f-hat of (66), its adaptation (67) (F_omega' = Gamma5 e_omega, "
        "Gamma5 = gamma5 |xi(0)|^2) and omega_c of (21).  With the law's g-hat equal to the plant's "
        f"(Ghat_W = G_W), the constant coefficient is {sp.sstr(yconst.subs(Gh_W, G_W))} < 0 for every "
        "positive gain and v_d != 0 (for any Ghat_W of the sign of G_W it is that times G_W/Ghat_W): a "
        "real root in the right half-plane.  This is why the printed controller fails for every gain "
        "even where its longitudinal loop is stable; the certainty-equivalence law (-f-hat + omega_c') "
        "gives +Gamma5 lambda1 v_d^2 G_W/Ghat_W (tests/test_composite.py)."))
    return out
