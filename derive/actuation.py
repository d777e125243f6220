"""Body-mounted motors: the input matrix and the input gains for ``actuation = "body"``.

The paper's B-bar (Section 2.3) has a zero third row: the wheel torques react on
nothing that is modelled.  In a real WIP the stator of each motor sits on the
chassis, which pitches with theta, so the motor's power is tau_i (theta_i' - theta')
(``euler_lagrange.motor_rates``).  B-bar follows from that virtual work by the same
projection S^T as the paper's (``reduction.reduced_matrices("body")``); nothing is
typed in here.  This module only states what changes, and checks that
z^T B-bar tau is the motors' power for both actuations.
"""
from __future__ import annotations

import sympy as sp

from . import euler_lagrange as el
from . import kinematics as kin
from . import reduction as red
from . import subsystems as sub
from . import symbols as s

from .record import DESIGN


def _in_z(expr):
    """An expression in q' written in z = [v, omega, theta'] (constraint applied)."""
    return s.tidy(sp.sympify(expr).subs(kin.qd_of_body, simultaneous=True).subs(s.v_lat, 0))


def _is_zero(e):
    """e == 0 for a rational function of the parameters and of sin/cos of the angles."""
    return s.tidy(sp.numer(sp.together(e))) == 0


def motor_power(actuation):
    """sum_i tau_i * (rate of motor i) in z, from ``euler_lagrange.motor_rates``."""
    return _in_z((s.tau.T * el.motor_rates(actuation))[0, 0])


def power_defect(actuation):
    """z^T B-bar tau minus the motors' power; zero iff B-bar is the virtual work's."""
    B = red.reduced_matrices(actuation)[3]
    return s.tidy((s.z.T * B * s.tau)[0, 0] - motor_power(actuation))


def _paper_numbers():
    """Section 6 values with wipcas's J_c = m_c r^2/2 (README, parameter choices)."""
    from . import printed as pr
    vals = {getattr(s, k): v for k, v in pr.SECTION6.items()}
    vals[s.J_c] = vals[s.m_c] * vals[s.r] ** 2 / 2
    vals[s.g] = 9.81
    return vals


def records(Record):
    """Design records: B-bar for body-mounted motors and what it does to g_v, g_theta."""
    out = []
    B = {a: red.reduced_matrices(a)[3] for a in el.ACTUATIONS}
    for a in el.ACTUATIONS:
        defect = power_defect(a)
        if defect != 0:
            raise ArithmeticError(f"z^T B-bar tau is not the motors' power for actuation {a}: {defect}")
    dB = (B["body"] - B["wheel"]).applyfunc(s.tidy)
    body, wheel = red.reduced_matrices("body"), red.reduced_matrices("wheel")
    if any((body[k] - wheel[k]).applyfunc(s.tidy) != sp.zeros(*wheel[k].shape) for k in (0, 1, 2)):
        raise ArithmeticError("M-bar, V_m or G-bar depend on the actuation")
    out.append(Record(
        "B_bar, body-mounted motors (actuation = body)", "(12), Section 2.3",
        "(not in the paper: its B-bar reacts on nothing)",
        f"B_bar = {sp.sstr(B['body'])}",
        DESIGN,
        "Virtual work of motors whose stators sit on the chassis: "
        f"{sp.sstr(motor_power('body'))} (the wheels turn relative to the pitching body).  "
        f"Projected with S^T as for the wheel actuation; body - wheel = {sp.sstr(dB)}, i.e. the "
        "chassis feels the reaction -(tau_l + tau_r) and the yaw row is unchanged (the reaction is "
        "about the axle).  z^T B_bar tau equals the motors' power for both actuations, and "
        "M-bar, V_m, G-bar do not depend on the actuation.  Exported as wip_plant_body, "
        "wip_matrices_body, wip_subsystems_body."))

    w, b = sub.derived_subsystems("wheel"), sub.derived_subsystems("body")
    for k in ("f_omega", "g_omega", "f_v", "f_theta"):
        if not _is_zero(w[k] - b[k]):
            raise ArithmeticError(f"{k} depends on the actuation")
    # compact forms of the tau_v gains, each verified against the derivation
    Om = sub.J_theta * sub.m_v - s.m_p**2 * s.l**2 * sp.cos(s.theta) ** 2
    mv, Jt, Omega = sp.symbols("m_v J_theta Omega", positive=True)
    lpc = s.m_p * s.l * sp.cos(s.theta)
    compact = {("wheel", "g_v"): (Jt, sub.J_theta), ("wheel", "g_theta"): (-lpc, -lpc),
               ("body", "g_v"): (Jt + lpc * s.r, sub.J_theta + lpc * s.r),
               ("body", "g_theta"): (-(mv * s.r + lpc), -(sub.m_v * s.r + lpc))}
    shown = {}
    for (a, k), (pretty, expanded) in compact.items():
        if not _is_zero(sub.derived_subsystems(a)[k] - expanded / (Om * s.r)):
            raise ArithmeticError(f"{k} ({a}) is not ({expanded})/(Omega r)")
        shown[a, k] = f"({sp.sstr(pretty)})/(Omega*r)"
    ratio = {k: sp.cancel(compact["body", k][0] / compact["wheel", k][0]).subs(s.theta, 0)
             for k in ("g_v", "g_theta")}
    vals = _paper_numbers()
    rnum = {k: float(ratio[k].subs({Jt: sub.J_theta, mv: sub.m_v}).subs(vals)) for k in ratio}
    mvr, mpl = float((sub.m_v * s.r).subs(vals)), float((s.m_p * s.l).subs(vals))
    Jt, mplr = float(sub.J_theta.subs(vals)), float((s.m_p * s.l * s.r).subs(vals))
    out.append(Record(
        "g_v, g_theta, body-mounted motors", "(17), (18), actuation = body",
        f"wheel: g_v = {shown['wheel', 'g_v']}, g_theta = {shown['wheel', 'g_theta']}",
        f"body: g_v = {shown['body', 'g_v']}, g_theta = {shown['body', 'g_theta']}",
        DESIGN,
        "m_v, J_theta, Omega as after (18).  f_omega, g_omega, f_v, f_theta are the same for both actuations; only the tau_v gains change.  "
        f"At rest (theta = 0) body/wheel = {sp.sstr(ratio['g_v'])} for g_v and {sp.sstr(ratio['g_theta'])} "
        f"for g_theta: {rnum['g_v']:.3g} and {rnum['g_theta']:.3g} on the Section 6 vehicle (J_c = m_c r^2/2).  "
        "g_theta keeps its sign at rest (negative: driving forward pitches the body back) but is larger, "
        "because the reaction pitches the body directly.  In wheel mode g_theta vanishes and changes sign at "
        "theta = +-pi/2; in body mode it vanishes only where cos(theta) = -m_v r/(m_p l), which needs "
        f"m_p l > m_v r ({mpl:g} vs {mvr:g} kg m on the Section 6 vehicle: "
        f"{'it does' if mpl > mvr else 'never'}).  Body-mode g_v vanishes "
        f"where cos(theta) = -J_theta/(m_p l r), possible only below the axle and if J_theta < m_p l r "
        f"({Jt:g} vs {mplr:g} kg m^2 here: {'it does' if Jt < mplr else 'never'}).  (37) no longer holds in body mode: the theta row "
        "carries -tau_v/J_theta directly, so v' is not the only input the body feels.  A controller "
        "that believes the wheel actuation therefore underestimates g_theta by the factor above."))
    return out
