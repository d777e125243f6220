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
    return out
