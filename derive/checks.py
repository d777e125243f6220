"""Check every printed closed form of Yue et al. (2015) against the derivation.

Each check gives a :class:`Record` ``{"item", "equation", "printed", "derived",
"verdict", "detail"}``.  A difference is first simplified symbolically and
then also evaluated at seeded random points (positive parameters, any angles
and rates); ``agrees`` needs both to vanish.  Properties 1 and 2 are proved
symbolically for the derived and the printed matrices, and the Section 6
numbers are checked for physical consistency.
"""
from __future__ import annotations

import numpy as np
import sympy as sp

from . import actuation
from . import composite
from . import control
from . import energies as en
from . import kinematics as kin
from . import printed as pr
from . import reduction as red
from . import sensors
from . import subsystems as sub
from . import symbols as s
from .record import AGREES, DIFFERS, Record

SEED = 20150817  # the paper's acceptance date; any fixed seed will do
N_POINTS = 40
REL_TOL = 1e-9


def _str(e):
    return sp.sstr(e) if not isinstance(e, str) else e


def _sample(symbols, rng):
    vals = {}
    for sym in sorted(symbols, key=str):
        if sym.is_positive:
            vals[sym] = rng.uniform(0.2, 3.0, N_POINTS)
        elif sym in (s.phi, s.theta):
            vals[sym] = rng.uniform(-np.pi, np.pi, N_POINTS)
        else:
            vals[sym] = rng.uniform(-2.0, 2.0, N_POINTS)
    return vals


def numeric_max_rel(a, b, seed=SEED):
    """max |a - b| / max(1, |a|, |b|) over seeded random points."""
    a, b = sp.sympify(a), sp.sympify(b)
    syms = sorted((a.free_symbols | b.free_symbols), key=str)
    if not syms:
        return abs(float(a - b)) / max(1.0, abs(float(a)), abs(float(b)))
    rng = np.random.default_rng(seed)
    vals = _sample(syms, rng)
    fa = sp.lambdify(syms, a, "numpy")
    fb = sp.lambdify(syms, b, "numpy")
    va = np.broadcast_to(fa(*[vals[k] for k in syms]), (N_POINTS,))
    vb = np.broadcast_to(fb(*[vals[k] for k in syms]), (N_POINTS,))
    scale = np.maximum(1.0, np.maximum(np.abs(va), np.abs(vb)))
    return float(np.max(np.abs(va - vb) / scale))


def symbolic_difference(a, b):
    diff = s.tidy(sp.together(sp.sympify(a) - sp.sympify(b)))
    diff = sp.factor(sp.together(diff))
    if diff != 0:
        diff = sp.factor(sp.trigsimp(diff))
    return diff


def compare(item, equation, printed, derived, note_agree="", note_differ=""):
    """Compare a printed scalar or matrix with the derived one."""
    P, D = sp.Matrix([printed]) if not hasattr(printed, "shape") else printed, \
        sp.Matrix([derived]) if not hasattr(derived, "shape") else derived
    if P.shape != D.shape:
        raise ValueError(f"{item}: shapes differ {P.shape} vs {D.shape}")
    diffs = P.copy()
    worst = 0.0
    for i in range(P.rows):
        for j in range(P.cols):
            diffs[i, j] = symbolic_difference(P[i, j], D[i, j])
            worst = max(worst, numeric_max_rel(P[i, j], D[i, j]))
    sym_zero = all(e == 0 for e in diffs)
    num_zero = worst <= REL_TOL
    if sym_zero and num_zero:
        verdict = AGREES
        detail = (f"printed - derived simplifies to 0; relative difference at {N_POINTS} random points "
                  f"below {REL_TOL:.0e}.")
        if note_agree:
            detail += " " + note_agree
    else:
        verdict = DIFFERS
        shown = diffs[0, 0] if diffs.shape == (1, 1) else diffs
        detail = (f"printed - derived = {sp.sstr(shown)}"
                  f"{'' if sym_zero else ''}; max relative difference at {N_POINTS} random points "
                  f"{worst:.1e}.")
        if sym_zero and not num_zero:
            detail += " (symbolic simplification reached 0 but the numbers disagree)"
        if note_differ:
            detail += " " + note_differ
    p_str = _str(printed if not (hasattr(printed, "shape") and printed.shape == (1, 1)) else printed[0, 0])
    d_str = _str(derived if not (hasattr(derived, "shape") and derived.shape == (1, 1)) else derived[0, 0])
    return Record(item, equation, p_str, d_str, verdict, detail)


def compare_entries(name, equation, printed, derived, notes=None):
    notes = notes or {}
    recs = []
    for i in range(printed.rows):
        for j in range(printed.cols):
            key = f"{name}[{i + 1},{j + 1}]"
            recs.append(compare(key, equation, printed[i, j], derived[i, j],
                                note_differ=notes.get((i, j), "")))
    return recs


# ------------------------------------------------------------------ properties
def property1(M, label, equation="Section 2.3, Property 1"):
    """M symmetric and positive definite for every theta and positive parameters:
    leading principal minors, each proved positive by sympy's assumptions after
    writing cos^2 = 1 - sin^2 (every term is then a product of positive symbols
    and even powers of sin)."""
    sym = (M - M.T).applyfunc(sp.simplify) == sp.zeros(*M.shape)
    minors = [M[:k, :k].det() for k in (1, 2, 3)]
    proofs = []
    ok = sym
    for k, mnr in enumerate(minors, 1):
        e = _in_sin_theta(mnr)
        terms = sp.Add.make_args(e)
        pos = all(t.is_nonnegative for t in terms) and any(t.is_positive for t in terms)
        proofs.append(f"minor {k} = {sp.sstr(sp.factor(e))}: "
                      + ("a sum of non-negative terms, one strictly positive, so > 0" if pos
                         else "not provably > 0"))
        ok = ok and bool(pos)
    detail = ("symmetric; " if sym else "NOT symmetric; ") + "; ".join(proofs)
    return Record(f"Property 1 ({label})", equation,
                  "M-bar symmetric positive definite", "symmetric" if sym else "not symmetric",
                  AGREES if ok else DIFFERS, detail)


def _in_sin_theta(e):
    """Expand with every cos(theta)^2 written as 1 - sin(theta)^2 (odd powers kept)."""
    st, ct = sp.sin(s.theta), sp.cos(s.theta)
    e = sp.expand(sp.expand_trig(sp.together(e) if False else e))
    e = e.replace(lambda a: a.is_Pow and a.base == ct and a.exp.is_Integer and a.exp >= 2,
                  lambda a: ct ** (int(a.exp) % 2) * (1 - st**2) ** (int(a.exp) // 2))
    return sp.expand(e)


def skew_defect(M, V):
    """N + N^T with N = dM/dt - 2 V_m, dM/dt = theta' dM/dtheta."""
    N = M.diff(s.theta) * s.thetad - 2 * V
    return (N + N.T).applyfunc(lambda e: sp.factor(sp.trigsimp(s.tidy(e))))


def property2(M, V, label):
    defect = skew_defect(M, V)
    ok = defect == sp.zeros(3, 3)
    detail = ("dM/dt - 2 V_m + (dM/dt - 2 V_m)^T = 0 identically." if ok else
              f"(dM/dt - 2 V_m) + (dM/dt - 2 V_m)^T = {sp.sstr(defect)} != 0.")
    return Record(f"Property 2 ({label})", "Section 2.3, Property 2",
                  "dM/dt - 2 V_m skew-symmetric", "skew-symmetric" if ok else "not skew-symmetric",
                  AGREES if ok else DIFFERS, detail)


def power_imbalance(M, V):
    """Unforced dE/dt = z^T (dM/dt/2 - V_m) z (with G = dU/dq); zero for a passive model."""
    Md = M.diff(s.theta) * s.thetad
    return sp.factor(sp.trigsimp(s.tidy((s.z.T * (Md / 2 - V) * s.z)[0, 0])))


# ------------------------------------------------------------------ all checks
def run_all():
    recs: list[Record] = []
    M, V, G, B, Vc, W = red.reduced_matrices()

    # (7)-(11) energies
    recs.append(compare("T_w", "(7)", pr.T_w, en.constrained(en.T_w),
                        note_agree="(7) is the wheels' rolling energy only: it omits the wheels' yaw "
                                   "inertia (their spin about the vertical axis when omega != 0).  wipcas "
                                   "folds that into J_v, against Table 1's definition of J_v (chassis and "
                                   "pendulum about the vertical axis); the lumped J_phi of (16) holds it."))
    recs.append(compare("T_c", "(8)", pr.T_c, en.constrained(en.T_c)))
    recs.append(compare("T_p", "(9)", pr.T_p, en.constrained(en.T_p),
                        note_agree="With the lateral velocity kept, T_p has the extra term "
                                   "m_p*l*omega*v_lat*sin(theta) + m_p*v_lat**2/2, which is what the "
                                   "constraint-after-differentiation procedure retains."))
    recs.append(compare("U", "(10)", pr.U, en.U))
    recs.append(compare("L", "(11)", pr.L_qd, en.lagrangian_constrained_in_qd(),
                        note_agree="(11) is L with the constraint v_lat = 0 already applied; "
                                   "it is not the Lagrangian from which (12) may be formed (see item "
                                   "'constraint substitution order')."))

    # (13)
    recs.append(compare("S(q)", "(13)", pr.S, red.S,
                        note_agree=f"S^T A^T = {sp.sstr((red.S.T * red.A.T).applyfunc(sp.simplify).T)} "
                                   "with the constraint row A = [-sin(phi), cos(phi), 0, 0]."))
    recs.append(Record("z ordering", "(13)", "z = [omega, v, theta_dot] (text after (12))",
                       "z = [v, omega, theta_dot]", DIFFERS,
                       "The text orders z as [omega, v, theta']; the printed M-bar, B-bar and S(q) "
                       "(first column multiplies v) use [v, omega, theta'].  wipcas uses "
                       "[v, omega, theta'] everywhere."))

    # lumped quantities from the energy (constraint applied)
    Tb = en.constrained(en.T)
    Jphi_der = sp.diff(Tb, s.omega, 2).subs(s.theta, 0)
    recs.append(compare("J_phi", "Section 2.3", pr.J_phi_def, Jphi_der,
                        note_agree="Derived as d^2T/domega^2 at theta = 0."))
    recs.append(compare("m_v", "Section 2.3", pr.m_v, sp.diff(Tb, s.v, 2),
                        note_agree="Derived as d^2T/dv^2."))
    recs.append(compare("J_theta", "(18)", pr.J_theta, sp.diff(Tb, s.thetad, 2).subs(s.theta, 0),
                        note_agree="Derived as d^2T/dtheta'^2 (independent of theta)."))
    recs.append(compare("Omega", "(18)", pr.Omega, M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0],
                        note_agree="Derived as the determinant of the (v, theta) block of M-bar."))

    # Section 2.3 matrices
    recs.append(compare("M_bar", "Section 2.3", pr.M, M))
    recs.extend(compare_entries("M_bar", "Section 2.3", pr.M, M))
    recs.append(compare("V_m", "Section 2.3", pr.V, V,
                        note_differ="Derived V_m = Christoffel part of M-bar + the skew-symmetric "
                                    "nonholonomic part W = " + sp.sstr(W) + "."))
    notes_v = {
        (0, 1): "Missing gyroscopic term -m_p*l*omega*sin(theta) from the constraint (centripetal "
                "force on the pendulum's forward offset); appears only when the constraint is applied "
                "after differentiation.",
        (1, 0): "Missing gyroscopic term m_p*l*omega*sin(theta), the skew partner of V_m[1,2].",
        (1, 1): "Sign: the Christoffel symbol is +(1/2) m_p l^2 sin(2 theta) theta'.",
        (1, 2): "Sign: the Christoffel symbol is +(1/2) m_p l^2 sin(2 theta) omega.",
    }
    recs.extend(compare_entries("V_m", "Section 2.3", pr.V, V, notes_v))
    recs.append(compare("G_bar", "Section 2.3", pr.G, G))
    recs.append(compare("B_bar", "Section 2.3", pr.B, B,
                        note_differ="From the virtual work tau_l*d(theta_l) + tau_r*d(theta_r) with "
                                    "theta_r' - theta_l' = omega*d/r, the yaw row is (d/(2r))[-1, 1]: "
                                    "the printed B-bar doubles it (it would be right if d were the "
                                    "half-track)."))
    recs.extend(compare_entries("B_bar", "Section 2.3", pr.B, B))

    # power of the wheel torques: B-bar from virtual work
    power = s.tau_l * kin.theta_l_dot + s.tau_r * kin.theta_r_dot
    power_z = sp.expand(power.subs(kin.qd_of_body, simultaneous=True).subs(s.v_lat, 0)
                        .subs(s.phid, s.omega))
    for label, Bm in (("derived", B), ("printed", pr.B)):
        recs.append(compare(f"wheel power z^T B tau ({label} B_bar)", "Section 2.3",
                            power_z, sp.expand((s.z.T * Bm * s.tau)[0, 0]),
                            note_agree="Equals tau_l*theta_l' + tau_r*theta_r'.",
                            note_differ="Is not tau_l*theta_l' + tau_r*theta_r', so this B-bar "
                                        "does not represent the wheel torques' power."))

    # constraint order
    Mb, nb, Gb, Bb = red.split(red.reduce_before())
    _, na, _, _ = red.split(red.reduce_after())
    dn = (na - nb).applyfunc(lambda e: sp.factor(s.tidy(e)))
    recs.append(Record(
        "constraint substitution order", "(11)-(13)",
        "v_lat = 0 substituted into L (11), then (12) and S^T",
        "(12) from the full Lagrangian, then q' = S z and S^T (Lagrange-d'Alembert)",
        DIFFERS if dn != sp.zeros(3, 1) else AGREES,
        "M-bar, G-bar and B-bar are the same either way; the velocity terms differ by "
        f"n_after - n_before = {sp.sstr(dn.T)} (rows v, omega, theta').  These are the "
        "gyroscopic terms of W; substituting before differentiation drops them.  wipcas uses the "
        "after-differentiation equations, which are the correct ones for a nonholonomic constraint."))

    # subsystems (16)-(18) and (37)
    der = sub.derived_subsystems()
    bef = sub.split_affine(sub.solve_dynamics(Mb, red.christoffel_V(Mb), Gb, Bb))
    own = sub.printed_subsystems()
    for key, eq in (("f_omega", "(16)"), ("g_omega", "(16)"), ("f_v", "(17)"), ("g_v", "(17)"),
                    ("f_theta", "(18)"), ("g_theta", "(18)")):
        printed_form = getattr(pr, key)
        extra = []
        same_before = symbolic_difference(printed_form, bef[key]) == 0
        same_own = symbolic_difference(printed_form, own[key]) == 0
        extra.append("Matches the constraint-before-differentiation equations."
                     if same_before else "Does not match the constraint-before-differentiation equations either.")
        extra.append("Consistent with the paper's own printed M-bar, V_m, G-bar, B-bar."
                     if same_own else "Not consistent with the paper's own printed M-bar, V_m, G-bar, B-bar.")
        recs.append(compare(key, eq, printed_form, der[key],
                            note_agree=" ".join(extra), note_differ=" ".join(extra)))
    recs.append(compare("theta'' with virtual input v'", "(37)", pr.eq37, sub.virtual_input_form(),
                        note_agree="Third row of (6) solved for theta''; the gyroscopic terms do not "
                                   "enter this row."))
    recs.extend(control.records_all(B))

    # properties
    recs.append(property1(M, "derived"))
    recs.append(property1(pr.M, "printed"))
    recs.append(property2(M, V, "derived V_m"))
    recs.append(property2(pr.M, pr.V, "printed V_m"))
    for label, (Mm, Vm) in (("derived", (M, V)), ("printed", (pr.M, pr.V))):
        p = power_imbalance(Mm, Vm)
        recs.append(Record(
            f"unforced energy balance ({label} model)", "Section 2.3, Property 2",
            "dE/dt = 0 for tau = 0", f"dE/dt = {sp.sstr(p)}", AGREES if p == 0 else DIFFERS,
            "dE/dt = z^T (dM/dt/2 - V_m) z for tau = 0." + (
                "" if p == 0 else " The printed model creates or destroys energy; "
                                  "integrating it does not conserve T + U.")))

    recs.extend(composite.records())
    recs.extend(actuation.records(Record))
    recs.extend(sensors.records(Record))
    recs.extend(section6_checks())
    return recs


def section6_checks():
    p = pr.SECTION6
    recs = []
    Jv = p["J_phi"] - 0.5 * (p["m_w"] + p["J_w"] / p["r"] ** 2) * p["d"] ** 2
    recs.append(Record(
        "J_v implied by J_phi", "Section 6",
        f"J_phi = {p['J_phi']} kg m^2 with m_w = {p['m_w']}, J_w = {p['J_w']}, r = {p['r']}, d = {p['d']}",
        f"J_v = J_phi - (m_w + J_w/r^2) d^2/2 = {Jv:g} kg m^2",
        AGREES if Jv >= 0 else DIFFERS,
        "The yaw inertia of chassis and pendulum cannot be negative; the printed J_phi is smaller "
        "than the wheels' own contribution (m_w + J_w/r^2) d^2/2 = "
        f"{0.5 * (p['m_w'] + p['J_w'] / p['r'] ** 2) * p['d'] ** 2:g} kg m^2.  wipcas uses the "
        "printed J_phi = 1.5 as the lumped parameter (the model only needs J_phi > 0)."))
    Jmax = p["m_w"] * p["r"] ** 2
    recs.append(Record(
        "wheel inertia bound", "Section 6",
        f"J_w = {p['J_w']} kg m^2, m_w = {p['m_w']} kg, r = {p['r']} m",
        f"J_w <= m_w r^2 = {Jmax:g} kg m^2 for any wheel whose mass lies within radius r",
        AGREES if p["J_w"] <= Jmax else DIFFERS,
        f"J_w is {p['J_w'] / Jmax:g} times the largest physically possible value (a thin ring); a "
        f"uniform disc would have {0.5 * Jmax:g} kg m^2.  Used as printed."))
    mv = p["m_p"] + p["m_c"] + 2 * p["m_w"] + 2 * p["J_w"] / p["r"] ** 2
    recs.append(Record(
        "m_v", "Section 6", "m_v = m_p + m_c + 2 m_w + 2 J_w/r^2",
        f"m_v = {mv:g} kg", AGREES,
        f"The wheel inertia term 2 J_w/r^2 = {2 * p['J_w'] / p['r'] ** 2:g} kg dominates m_v."))
    return recs
