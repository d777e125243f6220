"""Checks of Sections 3-5 of Yue et al. (2015), eqs (19)-(72), against SymPy derivations.

Each printed form is in ``printed.py``.  What is derived here:

* the posture error dynamics (20) by differentiating (19) along the rolling
  kinematics (13), and V1' (23), (24) by differentiating (22);
* the ideal law (26) -> (27), the fuzzy system (29)-(31), the certainty-equivalence
  law (32);
* for each subsystem (theta (38)-(48), v (49)-(59), omega (61)-(71)): the error
  dynamics by differentiating the error's definition along the plant, the adaptive
  laws as the unique ones that remove Theta* from V' (Theta-tilde = Theta-hat - Theta*),
  and V' under the printed law and adaptive laws.

Symbolic vectors have ``symbols.N_BASIS`` components; every identity is a sum over them.
"""
from __future__ import annotations

from functools import lru_cache

import sympy as sp

from . import printed as pr
from . import subsystems as sub
from . import symbols as s
from .record import AGREES, DIFFERS, NOT_CHECKABLE, Record

t = s.t
_dot = pr._dot


def _tidy(e, angles):
    """Canonical polynomial form in sin/cos of ``angles`` (as symbols.tidy for phi, theta)."""
    e = sp.expand(sp.expand_trig(sp.sympify(e)))
    for a in angles:
        e = sp.expand(s._reduce_sin_powers(e, a))
    return e


def _zero(e, angles=(s.theta,)):
    """e == 0 for a rational function of symbols and sin/cos of ``angles``."""
    return _tidy(sp.numer(sp.together(sp.expand(e))), angles) == 0


def _show(e, angles=(s.theta,)):
    return sp.sstr(sp.factor(_tidy(sp.together(sp.expand(e)), angles)))


def _rec(item, eq, printed, derived, verdict, detail):
    return Record(item, eq, printed if isinstance(printed, str) else sp.sstr(printed),
                  derived if isinstance(derived, str) else sp.sstr(derived), verdict, detail)


# ------------------------------------------------------------------ Section 2.4
def records_model_inputs(B):
    """(12), (14), (15) against the derived input matrix B (wheel actuation)."""
    lam = sp.Symbol("lambda_c", real=True)
    from . import reduction as red
    kills = (red.S.T * red.A.T * lam).applyfunc(sp.simplify) == sp.zeros(3, 1)
    out = [_rec(
        "Euler-Lagrange equations with generalised forces", "(12)",
        "d/dt dL/dq_i' - dL/dq_i = u_i, i = 1..4", "formed in derive/euler_lagrange.py",
        AGREES if kills else DIFFERS,
        "(12) is applied to the Lagrangian before the constraint is used (the full L with the "
        "lateral velocity; with the constrained form (11) it loses the gyroscopic terms, item "
        "'constraint substitution order'), with u_i the generalised forces of the motors' virtual "
        "work.  (12) omits the constraint force A^T lambda of (1); projecting with S^T removes it "
        f"anyway (S^T A^T lambda = 0: {'checked' if kills else 'FAILS'}), and the projection gives "
        "M-bar and G-bar as printed (items M_bar, G_bar).  So (12) is right as the step it is used for.")]
    tv, tw = pr.tau_v_def, pr.tau_w_def
    want = sp.Matrix([tv / s.r, s.d * tw / (2 * s.r), 0])
    ok = (B * s.tau - want).applyfunc(sp.simplify) == sp.zeros(3, 1)
    for eq, name, expr in (("(14)", "tau_v", tv), ("(15)", "tau_omega", tw)):
        out.append(_rec(
            f"{name} = {sp.sstr(expr)}", eq, f"{name} = {sp.sstr(expr)}",
            f"B_bar tau = [tau_v/r, d tau_omega/(2 r), 0]" if ok else sp.sstr(B * s.tau),
            AGREES if ok else DIFFERS,
            "With the derived B-bar, B-bar tau = [(tau_l + tau_r)/r, d(-tau_l + tau_r)/(2r), 0]: "
            "the v row sees only tau_v of (14) and the omega row only tau_omega of (15), so "
            "(16)-(18) split into a tau_omega and a tau_v part (their cross terms vanish, checked in "
            "derive/subsystems.py).  The printed B-bar gives d/r in place of d/(2r) (item B_bar)."))
    return out


# ------------------------------------------------------------------ Section 3
def records_planner():
    x, y, ph, xd, yd, pd = (sp.Function(n, real=True)(t) for n in ("x", "y", "phi", "x_d", "y_d", "phi_d"))
    R = sp.Matrix([[sp.cos(ph), sp.sin(ph), 0], [-sp.sin(ph), sp.cos(ph), 0], [0, 0, 1]])
    qe = R * sp.Matrix([xd - x, yd - y, pd - ph])                                   # (19)
    X, Y, P, XD, YD, PD = sp.symbols("x y phi x_d y_d phi_d", real=True)
    rates = {x.diff(t): s.v * sp.cos(ph), y.diff(t): s.v * sp.sin(ph), ph.diff(t): s.omega,
             xd.diff(t): s.v_d * sp.cos(pd), yd.diff(t): s.v_d * sp.sin(pd), pd.diff(t): s.omega_d}
    plain = {x: X, y: Y, ph: P, xd: XD, yd: YD, pd: PD}
    qe_dot = qe.diff(t).subs(rates).subs(plain)
    qe_plain = qe.subs(plain)
    by_q = {s.x_e: qe_plain[0], s.y_e: qe_plain[1], s.phi_e: qe_plain[2]}
    angles = (P, PD)
    d20 = (pr.eq20.subs(by_q, simultaneous=True) - qe_dot).applyfunc(lambda e: _tidy(e, angles))
    orth = (R.T * R).applyfunc(sp.simplify) == sp.eye(3)
    out = [
        _rec("posture error in the vehicle frame", "(19)", "q_e = R(phi) (q_d - q)",
             "R(phi)^T R(phi) = I" if orth else "R not orthogonal", NOT_CHECKABLE,
             "A definition (the error of the reference posture, in the vehicle frame).  Checked: the "
             "rotation is orthonormal, so q_e = 0 exactly when the posture equals the reference."),
        _rec("posture error dynamics", "(20)", pr.eq20, sp.sstr(qe_dot.T),
             AGREES if d20 == sp.zeros(3, 1) else DIFFERS,
             "Derived by differentiating (19) along x' = v cos(phi), y' = v sin(phi), phi' = omega (13) "
             "and a reference that moves the same way (x_d' = v_d cos(phi_d), y_d' = v_d sin(phi_d), "
             "phi_d' = omega_d); printed - derived = " + sp.sstr(d20.T) + ".  It holds only for a "
             "reference with that kinematics: Section 6's v_d = sqrt(x_d^2 + y_d^2) and phi_d = omega_d t "
             "are not (README, 'What the derivation found')."),
        _rec("trajectory planner", "(21)", pr.eq21, "(a design choice)", NOT_CHECKABLE,
             "The planner law is the authors' choice, nothing to derive it from.  Its property, V1' of "
             "(24), is checked under (24)."),
    ]
    V1 = pr.V1
    alt = s.x_e**2 / 2 + s.y_e**2 / 2 + 2 * sp.sin(s.phi_e / 2) ** 2 / s.lambda1
    nonneg = sp.simplify(V1 - alt) == 0 and all(a.is_nonnegative for a in sp.Add.make_args(alt))
    out.append(_rec("Lyapunov function of the planner", "(22)", V1, sp.sstr(alt),
                    AGREES if nonneg else DIFFERS,
                    "V1 = x_e^2/2 + y_e^2/2 + 2 sin(phi_e/2)^2/lambda1, a sum of non-negative terms for "
                    "lambda1 > 0, zero only at q_e = 0 (mod 2 pi in phi_e): 'clearly V1 >= 0' holds."))
    fx, fy, fp = (sp.Function(n, real=True)(t) for n in ("x_e", "y_e", "phi_e"))
    V1t = V1.subs({s.x_e: fx, s.y_e: fy, s.phi_e: fp}, simultaneous=True)
    e20 = pr.eq20   # (20) agrees with the derivation (above), so it is used for V1'
    V1dot = V1t.diff(t).subs({fx.diff(t): e20[0], fy.diff(t): e20[1], fp.diff(t): e20[2]}) \
        .subs({fx: s.x_e, fy: s.y_e, fp: s.phi_e})
    d23 = sp.factor(sp.expand(pr.eq23 - V1dot))
    out.append(_rec("V1' along the posture errors", "(23)", pr.eq23, V1dot,
                    AGREES if d23 == 0 else DIFFERS,
                    f"Differentiating (22) along (20): printed - derived = {sp.sstr(d23)}.  The y_e term "
                    "prints +omega x_e where (20) has -omega x_e (a misprint: with it the omega x_e y_e terms "
                    "would not cancel and (24) would not follow).  The first line of (23), "
                    "x_e x_e' + y_e y_e' + phi_e' sin(phi_e)/lambda1, is right."))
    closed = {s.v: pr.eq21[0], s.omega: pr.eq21[1]}
    d24 = sp.factor(sp.expand(V1dot.subs(closed, simultaneous=True) - pr.eq24))
    d24p = sp.factor(sp.expand(pr.eq23.subs(closed, simultaneous=True) - pr.eq24))
    out.append(_rec("V1' with the planner (21)", "(24)", pr.eq24,
                    sp.expand(V1dot.subs(closed, simultaneous=True)),
                    AGREES if d24 == 0 else DIFFERS,
                    f"(22) differentiated along (20) with v = v_c, omega = omega_c of (21): derived - printed "
                    f"= {sp.sstr(d24)}.  From the printed (23) instead it would be {sp.sstr(d24p)} off.  "
                    "(24) assumes ideal velocity tracking (v, omega) = (v_c, omega_c)."))
    out.append(_lasalle(V1dot, closed))
    return out


def _lasalle(V1dot, closed):
    """Theorem 3.1's last step: 'V1' <= 0 ... and LaSalle's invariance principle give q_e -> 0'."""
    Vc = sp.expand(V1dot.subs(closed, simultaneous=True))
    semidef = sp.diff(Vc, s.y_e) == 0                                  # y_e does not appear
    rates = pr.eq20.subs(closed, simultaneous=True)
    on_set = {s.x_e: 0, s.phi_e: 0}
    stop = rates.subs(on_set).subs({s.v_d: 0, s.omega_d: 0})
    rest_for_any_y = stop.applyfunc(sp.simplify) == sp.zeros(3, 1)
    phi_rate = sp.simplify(rates[2].subs(on_set))
    return _rec("LaSalle step of Theorem 3.1", "Theorem 3.1 (after (24))",
                "V1' <= 0; by the Lyapunov criterion and LaSalle's invariance principle q_e -> 0 for all "
                "initial conditions",
                f"V1' = {sp.sstr(Vc)} (free of y_e); on x_e = phi_e = 0: phi_e' = {sp.sstr(phi_rate)}; "
                f"with v_d = omega_d = 0 the rates there are {sp.sstr(stop.T)}",
                DIFFERS if (semidef and rest_for_any_y) else AGREES,
                "V1' (24) does not contain y_e, so it is only negative semidefinite: it vanishes on the whole "
                "line x_e = phi_e = 0.  The planner loop is time-varying through v_d(t), omega_d(t), so "
                "LaSalle's invariance principle (autonomous systems) does not apply as cited.  On that line "
                f"phi_e' = {sp.sstr(phi_rate)}, so y_e is forced to zero only while v_d stays away from zero "
                "(Barbalat's lemma with bounded v_d, v_d' and v_d not tending to 0 gives it).  For v_d = "
                "omega_d = 0 every (0, y_e, 0) is an equilibrium (derived above), so 'for all initial "
                "conditions' fails for a reference at rest.")


# ------------------------------------------------------------------ Section 4
def records_adaptive_basics():
    out = [_rec("n-th order affine system", "(25)", "x^(n) = f(x, ..., x^(n-1)) + g(x, ..., x^(n-1)) u",
                "(a definition)", NOT_CHECKABLE,
                "Defines the class of systems; nothing to derive.  The text calls u in R^n, but in (25) "
                "g u is added to the scalar x^(n), so u is a scalar; each of (16)-(18) is of this form "
                "with n = 1 (omega, v) or n = 2 (theta).")]
    f, g, ym3, e, kb = pr.f_gen, pr.g_gen, pr.ym3, pr.e_gen, pr.kbar
    e3 = ym3 - (f + g * pr.eq26)             # e = y_m - x: e^(3) = y_m''' - x''' with (25), (26)
    res = sp.simplify(pr.eq27.subs(pr.e3, e3))
    out.append(_rec("ideal law and error equation", "(26)-(27)", f"u* = {sp.sstr(pr.eq26)}; {sp.sstr(pr.eq27)} = 0",
                    f"e''' + kbar1 e'' + kbar2 e' + kbar3 e = {sp.sstr(res)}",
                    AGREES if res == 0 else DIFFERS,
                    "For n = 3 with e = y_m - x and k = [kbar_3, kbar_2, kbar_1]: substituting (26) into "
                    "(25) makes e''' = -k^T e, which is (27)."))
    out.append(_rec("fuzzy rule", "(28)", "IF x_1 is A_1^l1 and ... THEN f-hat is E^(l1...ln)",
                    "(a linguistic rule)", NOT_CHECKABLE,
                    "Defines the rule base (prod p_i rules) over which (29) sums; nothing to derive."))
    mu = sp.Matrix(2, 2, sp.symbols("mu11 mu12 mu21 mu22", positive=True))   # mu[i, l]: input i, set l
    yb = sp.Matrix(2, 2, sp.symbols("ybar11 ybar12 ybar21 ybar22", real=True))
    rules = [(a, b) for a in range(2) for b in range(2)]
    w = [mu[0, a] * mu[1, b] for a, b in rules]
    f29 = sum(yb[a, b] * wi for (a, b), wi in zip(rules, w)) / sum(w)        # (29)
    xi31 = [wi / sum(w) for wi in w]                                          # (31)
    f30 = sum(yb[a, b] * x for (a, b), x in zip(rules, xi31))                 # (30)
    same = sp.simplify(f29 - f30) == 0
    unity = sp.simplify(sum(xi31) - 1) == 0
    out.append(_rec("fuzzy system: centre average, product inference", "(29)-(31)",
                    "f-hat = sum ybar prod mu / sum prod mu = Theta^T xi, xi = prod mu / sum prod mu",
                    "checked for two inputs with two sets each", AGREES if same and unity else DIFFERS,
                    "(29) equals Theta_f^T xi (30) with xi of (31), and the xi sum to 1 (a convex "
                    "combination: |f-hat| <= max |Theta_f|, which matters for (39))."))
    d32 = sp.simplify(pr.eq32 - pr.eq26.subs({f: pr.fh_gen, g: pr.gh_gen}))
    out.append(_rec("indirect adaptive fuzzy law", "(32)", pr.eq32, pr.eq26.subs({f: pr.fh_gen, g: pr.gh_gen}),
                    AGREES if d32 == 0 else DIFFERS,
                    "(26) with f, g replaced by their estimates f-hat, g-hat (certainty equivalence); "
                    "with exact estimates it is (26), so the error obeys (27)."))
    out.append(_rec("fuzzy estimates f-hat, g-hat", "(33)-(34)", "f-hat = Theta_f-hat^T xi, g-hat = Theta_g-hat^T eta",
                    "(definitions)", NOT_CHECKABLE,
                    "(30) with the adapted parameters; nothing to derive.  eta may differ from xi; wipcas "
                    "uses the same basis (README)."))
    return out


def records_generic_laws(derived_f, derived_g):
    """(35)-(36) against the adaptive laws derived for the theta-subsystem."""
    sub_x = {pr.Xi: -s.s_surf, pr.Upsilon1: s.gamma1, pr.Upsilon2: s.gamma2}
    mf = (pr.eq35.subs(sub_x) - derived_f).applyfunc(sp.simplify) == sp.zeros(s.N_BASIS, 1)
    mg = (pr.eq36.subs(sub_x) - derived_g).applyfunc(sp.simplify) == sp.zeros(s.N_BASIS, 1)
    return [_rec("generic adaptive laws", "(35)-(36)",
                 f"Theta_f-hat' = {sp.sstr(pr.eq35.T)}; Theta_g-hat' = {sp.sstr(pr.eq36.T)}",
                 f"with Xi = -s: {'equal to the derived (44), (45)' if mf and mg else 'NOT the derived laws'}",
                 NOT_CHECKABLE,
                 "Xi is left undefined ('the additional terms in the controllers'), so the sign cannot be "
                 "checked by itself.  (35)-(36) carry a minus where (44), (45), (55), (56), (67), (68) carry a "
                 "plus; both are right for their error convention: the derivation (items (44), (45)) gives "
                 "Theta-hat' = +gamma e xi for an error e = state - reference (s, e_v, e_omega of Section 5), and "
                 "(35), (36) equal it exactly when Xi = -s, i.e. for an error measured as reference - state, "
                 "as e = y_m - x of Section 4.1 is.  (36) is printed twice, identically.")]


# ------------------------------------------------------------------ Section 5
def _time_derivative(V, e_sym):
    """dV/dt with e_sym and Theta-hat functions of time (Theta* constant); derivatives
    written err_dot and dTh_f, dTh_g."""
    funcs = {e_sym: sp.Function("E", real=True)(t)}
    for i in range(s.N_BASIS):
        funcs[s.Th_f[i]] = sp.Function(f"F{i}", real=True)(t)
        funcs[s.Th_g[i]] = sp.Function(f"G{i}", real=True)(t)
    Vt = V.subs(funcs, simultaneous=True)
    dV = Vt.diff(t)
    back = {funcs[e_sym].diff(t): s.err_dot}
    for i in range(s.N_BASIS):
        back[funcs[s.Th_f[i]].diff(t)] = s.dTh_f[i]
        back[funcs[s.Th_g[i]].diff(t)] = s.dTh_g[i]
    dV = dV.subs(back)
    return dV.subs({f: k for k, f in funcs.items()})


def _approx(sign):
    """f, g written through the optimal parameters: f = Theta*^T xi + sign*eps_f (sign = -1 is (41),
    (52), (64); +1 is how (47), (58), (70) use them)."""
    return (_dot(s.Th_fs, s.xi) + sign * s.eps_f, _dot(s.Th_gs, s.eta) + sign * s.eps_g)


@lru_cache(maxsize=None)
def error_dynamics(which):
    """(error symbol, w) with e' = f + g u + w, by differentiating the error's definition."""
    F, G, U = sp.symbols("F G U")
    if which == "theta":
        th = sp.Function("theta", real=True)(t)
        sdot = pr.eq38.subs({s.theta: th, s.thetad: th.diff(t)}).diff(t)           # (38)'
        sdot = sdot.subs(th.diff(t, 2), F + G * U).subs(th.diff(t), s.thetad)      # (18)
        return s.s_surf, sp.expand(sdot - F - G * U)
    vc, xv = sp.Function("v_c", real=True)(t), sp.Function("v", real=True)(t)
    ref_dot = s.vdot_c if which == "v" else s.omegadot_c
    edot = (xv - vc).diff(t).subs({xv.diff(t): F + G * U, vc.diff(t): ref_dot})      # e = x - x_c
    return (s.e_v if which == "v" else s.e_w), sp.expand(edot - F - G * U)


def _vdot(which, gammas, law, dThf, dThg, sign):
    e, w = error_dynamics(which)
    F, G = _approx(sign)
    edot = F + G * s.u_in + w
    V = e * edot + _dot(s.Th_f - s.Th_fs, dThf) / gammas[0] + _dot(s.Th_g - s.Th_gs, dThg) / gammas[1]
    return V.subs(s.u_in, law) if law is not None else V


def derived_laws(which, gammas):
    """Theta-hat' that remove Theta* from V' (the only ones, V' is linear in them)."""
    e, _ = error_dynamics(which)
    V = _vdot(which, gammas, None, s.dTh_f, s.dTh_g, -1)
    eqs = [sp.diff(V, c) for c in list(s.Th_fs) + list(s.Th_gs)]
    sol = sp.solve(eqs, list(s.dTh_f) + list(s.dTh_g), dict=True)[0]
    return s.dTh_f.subs(sol), s.dTh_g.subs(sol)


SUBSYSTEMS = {
    # which: (law eq, f-law eq, g-law eq, V eq, chain eq, V' eq, gammas, gains term, labels)
    "theta": dict(law=("(43)", pr.eq43), laws=(("(44)", pr.eq44), ("(45)", pr.eq45)),
                  V=("(46)", pr.V2), chain=("(47)", pr.eq47), result=("(48)", pr.eq48),
                  gammas=(s.gamma1, s.gamma2), K=s.k1 * sp.sign(s.s_surf) + s.k2 * s.s_surf,
                  name="theta-subsystem"),
    "v": dict(law=("(54)", pr.eq54), laws=(("(55)", pr.eq55), ("(56)", pr.eq56)),
              V=("(57)", pr.V3), chain=("(58)", pr.eq58), result=("(59)", pr.eq59),
              gammas=(s.gamma3, s.gamma4), K=s.k3 * s.e_v, name="v-subsystem"),
    "omega": dict(law=("(66)", pr.eq66), laws=(("(67)", pr.eq67), ("(68)", pr.eq68)),
                  V=("(69)", pr.V4), chain=("(70)", pr.eq70), result=("(71)", pr.eq71),
                  gammas=(s.gamma5, s.gamma6), K=s.k4 * s.e_w, name="omega-subsystem"),
}
DUPLICATES = {"(45)": "printed twice (the second copy without the dot on Theta-hat)",
              "(55)": "printed without the dot on Theta-hat",
              "(68)": "printed twice (the second copy without the dot on Theta-hat; (66)-(68) also "
                      "print Theta as theta)"}


def _ce_law(which, K):
    """The certainty-equivalence law: g-hat u = -f-hat - w - K, so that e' = -K + approximation terms."""
    _, w = error_dynamics(which)
    return (-_dot(s.Th_f, s.xi) - w - K) / _dot(s.Th_g, s.eta)


def records_subsystem(which):
    cfg = SUBSYSTEMS[which]
    e, w = error_dynamics(which)
    g1, g2 = cfg["gammas"]
    out = []
    # the control law with exact estimates (Theta-hat = Theta*, eps = 0)
    eq_law, law = cfg["law"]
    exact = {**{a: b for a, b in zip(s.Th_f, s.Th_fs)}, **{a: b for a, b in zip(s.Th_g, s.Th_gs)}}
    F, G = _approx(0)
    edot_exact = sp.simplify((F + G * law + w).subs(exact, simultaneous=True))
    defect = sp.simplify(edot_exact + cfg["K"]).subs(_dot(s.Th_fs, s.xi), sp.Symbol("f"))
    ce = _ce_law(which, cfg["K"])
    out.append(_rec(
        f"control law, {cfg['name']}", eq_law, law, ce, AGREES if defect == 0 else DIFFERS,
        f"With exact estimates (f-hat = f, g-hat = g), the error obeys e' = f + g u + ({sp.sstr(w)}) "
        f"(differentiating the error's definition along the plant), so the printed law gives "
        f"e' = -({sp.sstr(cfg['K'])}) + ({sp.sstr(defect)}) (f the true f).  The certainty-equivalence law (derived) "
        f"is g-hat u = -f-hat - ({sp.sstr(w)}) - ({sp.sstr(cfg['K'])}); the printed one has "
        + ("+c theta' instead of -c theta'." if which == "theta" else
           f"+f-hat instead of -f-hat and lacks the reference feed-forward {sp.sstr(-w)}.")))
    # adaptive laws: the sign
    df, dg = derived_laws(which, cfg["gammas"])
    for (eqn, printed_law), derived in zip(cfg["laws"], (df, dg)):
        same = (printed_law - derived).applyfunc(sp.simplify) == sp.zeros(s.N_BASIS, 1)
        extra = f"  {eqn} is {DUPLICATES[eqn]}." if eqn in DUPLICATES else ""
        out.append(_rec(
            f"adaptive law {'f-hat' if derived is df else 'g-hat'}, {cfg['name']}", eqn,
            sp.sstr(printed_law.T), sp.sstr(derived.T), AGREES if same else DIFFERS,
            "Sign verdict: with Theta-tilde = Theta-hat - Theta* and the error taken as state - reference, "
            "V' is free of Theta* only for this law (solved from dV'/dTheta* = 0); the printed sign "
            + ("is that one." if same else "is not.") + extra))
    # Lyapunov function: its derivative is the first line of the chain
    eqV, V = cfg["V"]
    dV = _time_derivative(V, e)
    eqC, chain = cfg["chain"]
    okV = sp.simplify(sp.expand(dV - chain[0])) == 0
    out.append(_rec(
        f"Lyapunov function, {cfg['name']}", eqV, V, dV, AGREES if okV else DIFFERS,
        f"Positive definite in the error and Theta-hat - Theta* (gammas > 0); its time derivative (Theta* "
        f"constant) is the first line of {eqC}: " + ("checked." if okV else "it is NOT.")
        + "  The paper writes Theta for Theta-hat in it."))
    # the chain
    true2 = sp.expand(e * (sp.Symbol("f_true") + sp.Symbol("g_true") * s.u_in + w))
    if which == "theta":
        line2 = sp.expand(chain[1] - chain[0].subs(s.err_dot, 0))
        F1, G1 = _approx(-1)
        want = sp.expand(e * (F1 + G1 * s.u_in + w))
        d2 = sp.factor(sp.expand(line2 - want))
        d43 = sp.factor(sp.expand(chain[3] - chain[2]))
        d32 = sp.factor(sp.expand(chain[2] - chain[1]))
        out.append(_rec(
            f"V' chain, {cfg['name']}", eqC, "four lines, transcribed in derive/printed.py",
            f"s s' + ... with s' = f_theta + g_theta u_theta + c theta' (38), (18)", DIFFERS,
            f"Line 2 - s s' (with f_theta = Theta*^T xi - eps_f from (41), (42)) = {sp.sstr(d2)}: the "
            "undefined lambda stands where differentiating (38) gives +c theta' (lambda = -c would do), "
            "and eps enters with the sign opposite to (41), (42).  Line 3 - line 2 = "
            f"{sp.sstr(d32)} (a correct step).  Line 4 - line 3 = {sp.sstr(d43)}: the factor s is missing "
            "in the Theta_g-tilde term.  Differentiated 'along (37)', it uses the f_theta + g_theta u "
            "form of (18)."))
    else:
        f_sym, g_sym = (pr.f_v_sym, pr.g_v_sym) if which == "v" else (pr.f_w_sym, pr.g_w_sym)
        line2 = sp.expand(chain[1] - chain[0].subs(s.err_dot, 0))
        want = sp.expand(e * (f_sym + g_sym * s.u_in + w))
        d2 = sp.factor(sp.expand(line2 - want))
        d54 = sp.factor(sp.expand(chain[3] - chain[2]))
        F1, G1 = _approx(+1)
        l4 = sp.expand(chain[2] - chain[0].subs(s.err_dot, 0))
        d4 = sp.factor(sp.expand(l4 - e * (F1 + G1 * s.u_in)))
        ref = "v_c" if which == "v" else "omega_c"
        eq_eps = "(52)-(53)" if which == "v" else "(64)-(65)"
        out.append(_rec(
            f"V' chain, {cfg['name']}", eqC, "lines 1, 2, 4, 5 transcribed in derive/printed.py",
            f"e e' + ... with e' = f + g u - {ref}'", DIFFERS,
            f"Line 2 - e e' = {sp.sstr(d2)}: it drops the -{ref}' of the error dynamics.  Line 4 writes "
            f"f + g u as Theta*^T xi + eps_f + (Theta*^T eta + eps_g) u (difference {sp.sstr(d4)}), the "
            f"opposite sign of eps to {eq_eps}.  Line 5 - line 4 = {sp.sstr(d54)}: Theta_g-hat stands where "
            "Theta_g-tilde belongs."
            + ("  Line 3 also names the last term Theta_g-omega (a typo)." if which == "v" else "")))
    # the result of the chain, V' under the printed law and printed adaptive laws
    eqR, result = cfg["result"]
    lf, lg = (pl for _, pl in cfg["laws"])
    with_abs = {sp.Abs(s.s_surf): s.s_surf * sp.sign(s.s_surf)}
    Vp = _vdot(which, cfg["gammas"], law, lf.subs(s.u_in, law), lg.subs(s.u_in, law), +1)
    res = sp.sympify(result).subs(with_abs).subs(s.u_in, law)
    dR = sp.factor(sp.cancel(sp.together(sp.expand(Vp - res))))
    Vc = _vdot(which, cfg["gammas"], ce, lf.subs(s.u_in, ce), lg.subs(s.u_in, ce), +1)
    dC = sp.cancel(sp.together(sp.expand(Vc - sp.sympify(result).subs(with_abs).subs(s.u_in, ce))))
    out.append(_rec(
        f"V' in closed loop, {cfg['name']}", eqR, result,
        "V' under " + f"{eq_law}, " + ", ".join(e_ for e_, _ in cfg["laws"]),
        AGREES if dR == 0 else DIFFERS,
        f"V' computed along the true error dynamics with the printed law {eq_law} and adaptive laws, "
        f"eps signed as the chain uses it: V' - {eqR} = {sp.sstr(dR)}.  With the certainty-equivalence law "
        f"instead, V' - {eqR} = {sp.sstr(dC)}"
        + (": (48) is what the corrected signs give." if which == "theta" else
           f": {eqR} is what the corrected law gives.")
        + "  'V' <= 0 since eps -> 0' is not shown: the minimum approximation errors are bounded, not "
          "vanishing, so V' <= 0 holds only outside a neighbourhood of the origin."))
    return out, (df, dg)


def records_eps(which):
    """(41)-(42), (52)-(53), (64)-(65): the sign of eps against its use in the chains."""
    eqn = {"theta": "(41)-(42)", "v": "(52)-(53)", "omega": "(64)-(65)"}[which]
    chain = {"theta": "(47)", "v": "(58)", "omega": "(70)"}[which]
    fsym = sp.Symbol("f", real=True)
    # (41): eps_f = f-hat(Theta*) - f  =>  f = Theta*^T xi - eps_f
    f_def = sp.solve(sp.Eq(s.eps_f, _dot(s.Th_fs, s.xi) - fsym), fsym)[0]
    f_use = _approx(+1)[0]
    diff = sp.simplify(f_use - f_def)
    extra = {"omega": "  The block prints eps_f-omega and eps_g-omega under (64) and eps_g-omega again "
                      "as (65)."}.get(which, "")
    return _rec(f"minimum approximation errors, {SUBSYSTEMS[which]['name']}", eqn,
                "eps_f = f-hat(x|Theta_f*) - f(x), eps_g = g-hat(x|Theta_g*) - g(x)",
                f"f = {sp.sstr(f_def)}; {chain} uses f = {sp.sstr(f_use)}", NOT_CHECKABLE,
                f"Definitions (of eps, given Theta*), nothing to derive them from.  Checked of them: "
                f"solved for f they give f = {sp.sstr(f_def)}.  {chain} substitutes f = {sp.sstr(f_use)} "
                f"(a difference of {sp.sstr(diff)}); that sign clash is a finding on the chain and is "
                f"recorded there (item 'V' chain'), not here.  The sign is immaterial for the argument "
                "(eps is only bounded)." + extra)


def records_optimal(which):
    """(39)-(40), (50)-(51), (62)-(63): Theta* as argmin of a sup over R^n."""
    d = sub.derived_subsystems()
    f, g = {"theta": ("f_theta", "g_theta"), "v": ("f_v", "g_v"), "omega": ("f_omega", "g_omega")}[which]
    eqn = {"theta": "(39)-(40)", "v": "(50)-(51)", "omega": "(62)-(63)"}[which]
    rates = (s.v, s.omega, s.thetad)
    num = sp.numer(sp.together(d[f]))
    deg = max(sp.Poly(num, *rates).total_degree(), 0)
    g_rates = d[g].free_symbols & set(rates)
    return _rec(f"optimal fuzzy parameters, {SUBSYSTEMS[which]['name']}", eqn,
                "Theta* = argmin over Omega of sup over x in R^n |f-hat(x|Theta) - f(x)| (and for g)",
                f"{f} has degree {deg} in the rates; {g} depends on {sorted(map(str, g_rates)) or 'no rate'}",
                NOT_CHECKABLE,
                f"Definitions.  As printed, with the sup over all of R^n, the one for {f} is not well posed: "
                f"{f} grows without bound in the rates (degree {deg}) while f-hat is a convex combination of "
                f"Theta (|f-hat| <= max |Theta|, (29)-(31)), so the sup is infinite for every Theta.  It is "
                f"meaningful on a compact set of states, where the universal approximation theorem holds.  "
                f"The one for {g} is well posed ({g} depends on theta only and is bounded).")


def records_error_dynamics():
    """(49) and (61) against the derived f_v, g_v, f_omega, g_omega with omega = e_omega + omega_c."""
    d = sub.derived_subsystems()
    wc = {s.omega: s.e_w + s.omega_c}
    out = []
    e49 = d["f_v"].subs(wc) - s.vdot_c + d["g_v"] * s.u_in
    d49 = pr.eq49 - e49
    Om = pr.Omega
    gyro = sp.together(pr.J_theta * s.m_p * s.l * (s.e_w + s.omega_c) ** 2 * sp.sin(s.theta) / Om)
    is_gyro = _zero(d49 + gyro)
    out.append(_rec("velocity error dynamics", "(49)", pr.eq49, e49,
                    AGREES if _zero(d49) else DIFFERS,
                    "e_v' = f_v + g_v u_v - v_c' with omega = e_omega + omega_c: printed - derived = "
                    + ("-J_theta m_p l omega^2 sin(theta)/Omega" if is_gyro else _show(d49))
                    + ": (49) inherits the missing gyroscopic term of f_v (17); the -v_c' is right.  It also "
                    "keeps only u_v of tau_v = u_theta + u_v (60): the term g_v u_theta is the 'disturbance' "
                    "of the text."))
    e61 = d["f_omega"].subs(wc) - s.omegadot_c + d["g_omega"] * s.u_in
    d61 = pr.eq61 - e61
    J5 = s.J_phi + s.m_p * s.l**2 * sp.sin(s.theta) ** 2
    gap = s.d * s.u_in / (2 * s.r * J5) + s.m_p * s.l * s.v * (s.e_w + s.omega_c) * sp.sin(s.theta) / J5
    is_gap = _zero(d61 - gap)
    out.append(_rec("yaw-rate error dynamics", "(61)", pr.eq61, e61,
                    AGREES if _zero(d61) else DIFFERS,
                    "e_omega' = f_omega + g_omega tau_omega - omega_c' with omega = e_omega + omega_c: printed "
                    "- derived = " + ("d tau_omega/(2 r J) + m_p l v omega sin(theta)/J, J = J_phi + m_p l^2 "
                                      "sin(theta)^2" if is_gap else _show(d61))
                    + ": (61) inherits the factor 2 in g_omega (d/r instead of d/(2r), item B_bar) and the gap "
                    "in f_omega (16), the gyroscopic v omega term; the -omega_c' is right."))
    return out


def records_surface_and_regulariser():
    th = sp.Function("theta", real=True)(t)
    sol = sp.dsolve(sp.Eq(pr.eq38.subs({s.thetad: th.diff(t), s.theta: th}), 0), th).rhs
    decays = sp.limit(sol, t, sp.oo) == 0
    out = [_rec("sliding surface, as printed", "(38)", pr.eq38, f"on s = 0: theta = {sp.sstr(sol)}",
                AGREES if decays else DIFFERS,
                "On s = 0, theta' = -c theta, so theta -> 0 for c > 0: the surface is a valid sliding "
                "surface for the theta-subsystem alone.  Its derivative s' = theta'' + c theta' is what (43) and "
                "(47) must use (items (43), (47)).  (60) then adds u_v, which this surface ignores (item (60)).")]
    gh, rho = pr.ghat72, s.rho
    crit = sp.solve(sp.diff(pr.eq72, gh), gh)
    peak = sp.simplify(max((pr.eq72.subs(gh, c_) for c_ in crit), key=lambda e: e.subs(rho, 1)))
    lim = sp.limit(pr.eq72, rho, 0)
    ok = sp.simplify(peak - 1 / (2 * sp.sqrt(rho))) == 0 and sp.simplify(lim - 1 / gh) == 0
    out.append(_rec("regularised inverse of g-hat", "(72)", pr.eq72,
                    f"max over g-hat = {sp.sstr(peak)}; limit rho -> 0 = {sp.sstr(lim)}",
                    AGREES if ok else DIFFERS,
                    "g-hat/(g-hat^2 + rho) has the sign of g-hat, is bounded by 1/(2 sqrt(rho)) (at "
                    "g-hat = sqrt(rho)) and tends to 1/g-hat as rho -> 0: it removes the singularity of "
                    "Remark 3, as claimed.  It distorts the law wherever g-hat^2 is not >> rho (README, "
                    "'normalised g-hat adaptation')."))
    return out


def records_all(B):
    """Every record of Sections 2.4-5 (but (16)-(18), (37), (60), which checks.py has)."""
    out = records_model_inputs(B)
    out += records_planner()
    out += records_adaptive_basics()
    theta, (df, dg) = records_subsystem("theta")
    out += records_generic_laws(df, dg)
    out.append(records_surface_and_regulariser()[0])
    out.append(records_optimal("theta"))
    out.append(records_eps("theta"))
    out += theta
    errs = records_error_dynamics()
    out.append(errs[0])
    out.append(records_optimal("v"))
    out.append(records_eps("v"))
    out += records_subsystem("v")[0]
    out.append(errs[1])
    out.append(records_optimal("omega"))
    out.append(records_eps("omega"))
    out += records_subsystem("omega")[0]
    out.append(records_surface_and_regulariser()[1])
    return out
