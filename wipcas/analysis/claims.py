"""The claims of Section 6's text, checked against one run.

Each claim gets an explicit, numeric criterion (written into ``claims.md``),
what the run measured, and a verdict: ``holds``, ``does not hold``,
or ``not applicable (...)``.  A fall refutes the claims of convergence ((a), (c), (d),
(d_s), Fig. 5, Fig. 7: "does not hold (fell at 1.13 s)"); "not applicable" is used only
where a claim cannot be evaluated (no data at 2.5 s, a quantity the variant does not
estimate, a reference that is not a circle).

The corrected controller does not estimate f_v, g_v (nor f_theta, g_theta)
separately: its single sliding surface s = theta' + c theta + c_v e_v needs the
composite f_s = f_theta + c_v f_v and g_s = g_theta + c_v g_v.  Claim (d) as the paper
states it (on f_v, g_v) and the composite version (d_s) are separate rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOLDS, FAILS = "holds", "does not hold"
NA_SHORT = "not applicable (run too short)"
NA_NOT_CIRCLE = "not applicable (the reference is not a circle)"
NA_NOT_DECLARED = "not applicable (not claimed for this variant)"

# criteria parameters
A_T, A_POS, A_ANG = 15.0, 0.02, 0.02
B_WIN, B_NEIGH, B_RATIO = (2.0, 3.0), ((1.0, 2.0), (3.0, 4.0)), 2.0
C_T, C_TH, C_THD = 5.0, 0.02, 0.05
#: (d): after D_T, max|f-hat - f| <= D_F_BAND x max|f| over the same window (the estimate
#: must explain at least half of the true signal: f-hat = 0 would meet a band of 1), and
#: max |g-hat - g| / |g| <= D_G_BAND (g is sign-definite, so a relative band is meaningful).
D_T, D_F_BAND, D_G_BAND = 5.0, 0.5, 0.05
E_T, E_DISAGREE, E_GROWTH = 5.0, 0.05, 1.1
#: ghat_omega(0) within this relative distance of g_omega(0) makes (e)'s "bounded" nearly trivial
E_TRIVIAL = 0.05
#: Fig. 7: after F7_T, |v - v_c| < F7_V and |omega - omega_c| < F7_W.  The bands have no source
#: in the paper: its text does not state them, and the printed Fig. 7 is not available to read
#: them off (only the text of the paper is).  They are wipcas's reading of "tracks".  A measured
#: value within F7_READ (relative) of its band is therefore "not decidable from the paper": a
#: band read off a printed plot is not known better than that.
F7_T, F7_V, F7_W = 10.0, 0.015, 1e-3
F7_READ = 0.10
NOT_DECIDABLE = "not decidable from the paper"
#: Fig. 5: after F5_T, the distance of the axle midpoint from the reference circle < F5_POS
F5_T, F5_POS = 15.0, 0.02

STATEMENTS = {
    "a": "The tracking errors x_e, y_e and phi_e converge to zero within 15 s (Fig. 6).",
    "b": "An abrupt change occurs in the velocity response at about 2.5 s (Fig. 7).",
    "c": "theta and theta_dot converge rapidly to zero (Fig. 8).",
    "d": "fhat_v, ghat_v and fhat_omega converge to their true values within a compact "
         "set in 5 s (Figs. 9, 10) -- as the paper states it, on f_v and g_v.",
    "d_s": "The same for the composite estimates fhat_s, ghat_s (f_s = f_theta + c_v f_v, "
           "g_s = g_theta + c_v g_v) of the corrected controller's single surface, and fhat_omega.",
    "e": "ghat_omega does not agree well with the true g_omega, but its error converges "
         "to a compact set (stays bounded) (Fig. 10).",
    "fig5": "The path converges to the reference circle (Fig. 5).",
    "fig7": "v and omega track the planner's v_c and omega_c (Fig. 7).",
}

#: claims a fall refutes (they say the closed loop converges); the others cannot be
#: evaluated without the data after the fall
REFUTED_BY_FALL = ("a", "c", "d", "d_s", "fig5", "fig7")


def fails_fell(t_fall) -> str:
    """Verdict of a convergence claim on a run that fell at ``t_fall`` (s): a fall refutes it."""
    return f"does not hold (fell at {t_fall:.2f} s)"


def na_fell(t_fall) -> str:
    """Verdict of a claim that cannot be evaluated on a run that fell at ``t_fall`` (s)."""
    return f"not applicable (fell at {t_fall:.2f} s)"


@dataclass(frozen=True)
class Claim:
    """One Section 6 claim evaluated on one run: its ``key`` (``a``, ``d_s``, ``fig7``, ...),
    the paper's ``statement``, the numeric ``criterion`` wipcas applies, what was ``measured``
    and the ``verdict`` (``holds``, ``does not hold ...`` or ``not applicable ...``)."""

    key: str
    statement: str
    criterion: str
    measured: str
    verdict: str


def _window(t, a, lo, hi=np.inf):
    m = (t >= lo) & (t <= hi)
    return a[m]


def _maxabs(x) -> float:
    return float(np.max(np.abs(x))) if np.size(x) else float("nan")


class _Run:
    """One run's columns and fall for the claim functions."""

    def __init__(self, columns: dict, info: dict, applicable=None):
        self.applicable = applicable
        self.info = info
        self.c = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
        self.t = self.c["t"]
        self.t_last = float(self.t[-1])
        self.fell = bool(info.get("fell"))
        self.t_fall = info.get("t_fall")
        if self.fell and self.t_fall is None:
            self.t_fall = self.t_last

    def begin(self):
        """(columns, t, t_last, a new list of claims, early): ``early(key, crit, need_t,
        detail)`` records the verdict of a run that fell or is too short in that list and
        returns True if it did."""
        out: list[Claim] = []
        fell, t_fall, t_last = self.fell, self.t_fall, self.t_last

        def early(key, crit, need_t, detail=""):
            """Record the verdict of a run that fell or is too short; True if recorded."""
            if fell:
                verdict = fails_fell(t_fall) if key in REFUTED_BY_FALL else na_fell(t_fall)
                why = ("a fall refutes a claim of convergence" if key in REFUTED_BY_FALL
                       else "the claim needs the data after the fall")
                out.append(Claim(key, STATEMENTS[key], crit,
                                 f"the vehicle fell at t = {t_fall:.3f} s ({why})" + detail, verdict))
                return True
            if t_last < need_t:
                out.append(Claim(key, STATEMENTS[key], crit,
                                 f"run ends at t = {t_last:g} s < {need_t:g} s", NA_SHORT))
                return True
            return False

        return self.c, self.t, self.t_last, out, early


def evaluate(columns: dict, info: dict, applicable=None) -> list[Claim]:
    """The claims for one run.  ``columns`` as in SimResult.columns (or read back from
    trajectory.csv); ``info`` needs ``fell`` and ``t_fall`` (metrics.json).  ``applicable``:
    the claim keys the controller's family declares (``ControllerFamily.claims``); the
    others are 'not applicable'.  None: every claim whose columns the run has.  One
    function per claim (:data:`CLAIMS`), in the order of the report."""
    run = _Run(columns, info, applicable)
    out = [claim for check in CLAIMS for claim in check(run)]
    if applicable is not None:         # the family does not make the claim at all
        out = [cl if cl.key in applicable or cl.verdict.startswith("not applicable")
               else Claim(cl.key, cl.statement, cl.criterion,
                          f"the {info.get('variant')} controller family does not declare this claim",
                          NA_NOT_DECLARED) for cl in out]
    return out


# (a) ------------------------------------------------------------------
def claim_a(run: "_Run") -> list[Claim]:
    """(a) posture errors converge."""
    c, t, t_last, out, early = run.begin()
    crit = (f"max over {A_T:g} s <= t <= t_end of |x_e|, |y_e| < {A_POS} m and of "
            f"|phi_e| < {A_ANG} rad (the run must reach t >= {A_T:g} s without falling)")
    if not early("a", crit, A_T):
        m = {k: _maxabs(_window(t, c[k], A_T)) for k in ("x_e", "y_e", "phi_e")}
        ok = m["x_e"] < A_POS and m["y_e"] < A_POS and m["phi_e"] < A_ANG
        meas = (f"for t >= {A_T:g} s: max|x_e| = {m['x_e']:.2e} m, max|y_e| = {m['y_e']:.2e} m, "
                f"max|phi_e| = {m['phi_e']:.2e} rad")
        out.append(Claim("a", STATEMENTS["a"], crit, meas, HOLDS if ok else FAILS))
    return out


# (b) ------------------------------------------------------------------
def claim_b(run: "_Run") -> list[Claim]:
    """(b) the kink in v."""
    c, t, t_last, out, early = run.begin()
    crit = (f"with a = |dv/dt| (central differences of v on the output grid): "
            f"max a over {B_WIN[0]:g}-{B_WIN[1]:g} s > {B_RATIO:g} x max a over the "
            f"neighbouring windows {B_NEIGH[0][0]:g}-{B_NEIGH[0][1]:g} s and "
            f"{B_NEIGH[1][0]:g}-{B_NEIGH[1][1]:g} s (a kink standing out from its "
            "surroundings, not a smooth oscillation)")
    if not early("b", crit, B_NEIGH[1][1]):
        acc = np.abs(np.gradient(c["v"], t))
        inside = _window(t, acc, *B_WIN)
        tin = _window(t, t, *B_WIN)
        neigh = np.concatenate([_window(t, acc, *w) for w in B_NEIGH])
        a_in, a_out = float(np.max(inside)), float(np.max(neigh))
        t_pk = float(tin[np.argmax(inside)])
        later = t >= 1.0
        t_glob = float(t[later][np.argmax(acc[later])])
        ok = a_in > B_RATIO * a_out
        meas = (f"max|dv/dt| = {a_in:.3f} m/s^2 at t = {t_pk:.2f} s inside the window vs "
                f"{a_out:.3f} m/s^2 in the neighbouring windows (ratio {a_in / a_out if a_out > 0 else float('inf'):.2f}); "
                f"largest |dv/dt| for t >= 1 s is at t = {t_glob:.2f} s")
        out.append(Claim("b", STATEMENTS["b"], crit, meas, HOLDS if ok else FAILS))
    return out


# (c) ------------------------------------------------------------------
def claim_c(run: "_Run") -> list[Claim]:
    """(c) the tilt settles."""
    c, t, t_last, out, early = run.begin()
    crit = (f"there is a time <= {C_T:g} s from which |theta| < {C_TH} rad and "
            f"|theta_dot| < {C_THD} rad/s hold to the end of the run")
    if not early("c", crit, C_T, f"; max|theta| before it = {_maxabs(c['theta']):.3f} rad"):
        from wipcas.sim.metrics import settle_time
        ok_mask = (np.abs(c["theta"]) < C_TH) & (np.abs(c["theta_dot"]) < C_THD)
        ts = settle_time(t, ok_mask)
        ok = ts is not None and ts <= C_T
        meas = (("never settles in the band" if ts is None else f"in the band from t = {ts:.2f} s")
                + f"; max|theta| = {_maxabs(c['theta']):.3f} rad, "
                f"max|theta_dot| = {_maxabs(c['theta_dot']):.3f} rad/s, "
                f"final |theta| = {abs(c['theta'][-1]):.1e} rad")
        out.append(Claim("c", STATEMENTS["c"], crit, meas, HOLDS if ok else FAILS))
    return out


# (d), (d_s) --------------------------------------------------------------
def claim_d(run: "_Run") -> list[Claim]:
    """(d), (d_s): the f and g estimates converge."""
    c, t, t_last, out, early = run.begin()
    applicable = run.applicable
    crit = (f"over t >= {D_T:g} s: for each f estimate, max|fhat - f| <= {D_F_BAND:g} x max|f| "
            f"over the same window (fhat = 0 would meet a band of 1); for each g estimate, "
            f"max |ghat - g|/|g| <= {D_G_BAND:.0%}")
    for key, pairs in (("d", (("fhat_v", "f_v", "f"), ("ghat_v", "g_v", "g"),
                              ("fhat_omega", "f_omega", "f"))),
                       ("d_s", (("fhat_s", "f_s", "f"), ("ghat_s", "g_s", "g"),
                                ("fhat_omega", "f_omega", "f")))):
        missing = [e for e, _, _ in pairs if e not in c]
        if applicable is not None and key not in applicable and not missing:
            missing = [e for e, _, _ in pairs]
        if missing:
            out.append(Claim(key, STATEMENTS[key], crit,
                             f"this controller does not estimate {', '.join(missing)}",
                             "not applicable (not estimated by this variant)"))
            continue
        if early(key, crit, D_T + 1.0):
            continue
        parts, ok = [], True
        for est, true, kind in pairs:
            w_err = _window(t, c[est] - c[true], D_T)
            w_true = _window(t, c[true], D_T)
            if kind == "f":
                err, band = _maxabs(w_err), D_F_BAND * _maxabs(w_true)
                good = err <= band
                parts.append(f"{est}: max err {err:.3g} vs band {band:.3g} "
                             f"({'in' if good else 'OUT'})")
            else:
                rel = float(np.max(np.abs(w_err) / np.abs(w_true)))
                good = rel <= D_G_BAND
                parts.append(f"{est}: max relative err {rel:.1%} vs band {D_G_BAND:.0%} "
                             f"({'in' if good else 'OUT'})")
            ok &= good
        out.append(Claim(key, STATEMENTS[key], crit, "; ".join(parts), HOLDS if ok else FAILS))
    return out


# (e) ------------------------------------------------------------------
def claim_e(run: "_Run") -> list[Claim]:
    """(e) ghat_omega disagrees but stays bounded."""
    c, t, t_last, out, early = run.begin()
    applicable = run.applicable
    crit = (f"e = ghat_omega - g_omega. 'Does not agree well': mean |e|/|g_omega| over the last "
            f"quarter of the run > {E_DISAGREE:.0%}.  'Bounded': e finite throughout and max|e| "
            f"over the last quarter <= {E_GROWTH:g} x max|e| over [{E_T:g} s, start of the last "
            "quarter] (not growing).  Holds if both.  When ghat_omega(0) starts within "
            f"{E_TRIVIAL:.0%} of g_omega(0), 'bounded' is nearly trivial and the table says so")
    if "ghat_omega" not in c or (applicable is not None and "e" not in applicable):
        out.append(Claim("e", STATEMENTS["e"], crit, "this controller does not estimate ghat_omega",
                         "not applicable (not estimated by this variant)"))
    elif not early("e", crit, 2 * E_T):
        e = c["ghat_omega"] - c["g_omega"]
        e0 = float(e[0] / c["g_omega"][0])
        tq = t[0] + 0.75 * (t_last - t[0])
        rel = float(np.mean(np.abs(_window(t, e, tq)) / np.abs(_window(t, c["g_omega"], tq))))
        late, mid = _maxabs(_window(t, e, tq)), _maxabs(_window(t, e, E_T, tq))
        finite = bool(np.all(np.isfinite(e)))
        disagree, bounded = rel > E_DISAGREE, finite and late <= E_GROWTH * mid
        trivial = abs(e0) <= E_TRIVIAL
        meas = (f"initial error ghat_omega(0)/g_omega(0) - 1 = {e0:+.1%}"
                + (" (starts at the true value: 'bounded' holds nearly trivially)" if trivial
                   else " (a wrong initial estimate)")
                + f"; mean relative error over t >= {tq:.1f} s = {rel:.1%} "
                f"({'disagrees' if disagree else 'agrees well'}); max|e| = {mid:.3g} on "
                f"[{E_T:g}, {tq:.1f}] s and {late:.3g} after ({'bounded' if bounded else 'GROWING'})")
        verdict = HOLDS if (disagree and bounded) else FAILS
        if trivial and verdict == HOLDS:
            verdict = "holds (trivially: ghat_omega starts at the true value)"
        out.append(Claim("e", STATEMENTS["e"], crit, meas, verdict))
    return out


# Fig. 5 ---------------------------------------------------------------
def claim_fig5(run: "_Run") -> list[Claim]:
    """Fig. 5: the path converges to the circle."""
    c, t, t_last, out, early = run.begin()
    crit = (f"the reference is a circle of radius R about the origin (|(x_d, y_d)| constant); "
            f"over t >= {F5_T:g} s, max | |(x, y)| - R | < {F5_POS} m")
    rad_d = np.hypot(c["x_d"], c["y_d"])
    R = float(np.median(rad_d))
    if not np.all(np.abs(rad_d - R) <= 1e-9 * max(R, 1.0)):
        out.append(Claim("fig5", STATEMENTS["fig5"], crit, "the reference is not a circle",
                         NA_NOT_CIRCLE))
    elif not early("fig5", crit, F5_T):
        dist = np.abs(np.hypot(c["x"], c["y"]) - R)
        late = _maxabs(_window(t, dist, F5_T))
        meas = (f"R = {R:g} m; max distance from the circle: {_maxabs(dist):.3g} m over the run, "
                f"{late:.3g} m for t >= {F5_T:g} s, {dist[-1]:.2g} m at the end")
        out.append(Claim("fig5", STATEMENTS["fig5"], crit, meas, HOLDS if late < F5_POS else FAILS))
    return out


# Fig. 7 ---------------------------------------------------------------
def claim_fig7(run: "_Run") -> list[Claim]:
    """Fig. 7: v and omega track v_c and omega_c."""
    c, t, t_last, out, early = run.begin()
    crit = (f"over t >= {F7_T:g} s, max|v - v_c| < {F7_V} m/s and max|omega - omega_c| < "
            f"{F7_W:g} rad/s; the bands are wipcas's (the paper states none and its Fig. 7 is not "
            f"available to read them off), so a value within {F7_READ:.0%} of its band is "
            f"'{NOT_DECIDABLE}'")
    if not early("fig7", crit, F7_T + 1.0):
        ev = np.abs(c["v"] - c["v_c"])
        ew = np.abs(c["omega"] - c["omega_c"])
        wv, ww = _window(t, ev, F7_T), _window(t, ew, F7_T)
        tt = _window(t, t, F7_T)
        mv, mw = float(np.max(wv)), float(np.max(ww))
        rv, rw = mv / F7_V - 1.0, mw / F7_W - 1.0            # relative margins (> 0: outside)
        meas = (f"for t >= {F7_T:g} s: max|v - v_c| = {mv:.4f} m/s (at t = {tt[np.argmax(wv)]:.2f} s, "
                f"{rv:+.1%} of the band), max|omega - omega_c| = {mw:.2e} rad/s (at t = "
                f"{tt[np.argmax(ww)]:.2f} s, {rw:+.1%} of the band)")
        out.append(Claim("fig7", STATEMENTS["fig7"], crit, meas, fig7_verdict(rv, rw)))
    return out


#: The claim functions in report order: each takes a :class:`_Run` and returns its claims
#: ((d) gives two: d and d_s)
CLAIMS = (claim_a, claim_b, claim_c, claim_d, claim_e, claim_fig5, claim_fig7)


def fig7_verdict(*margins: float) -> str:
    """Verdict from the relative margins measured/band - 1 of Fig. 7's bands: ``does not hold``
    if one is clearly outside (> F7_READ), ``holds`` if all are clearly inside (< -F7_READ),
    else ``not decidable from the paper`` (the bands are not known better than F7_READ)."""
    if any(m > F7_READ for m in margins):
        return FAILS
    if all(m < -F7_READ for m in margins):
        return HOLDS
    return NOT_DECIDABLE


def is_paper_scenario(scenario) -> bool:
    """True for a run of the paper's vehicle (Section 6's parameters): only such a run is graded
    against Section 6's claims and titled with the paper's figure numbers."""
    from wipcas.model.params import Params
    return scenario.vehicle == Params.paper()


# --------------------------------------------------------------------------- deviations
def deviations(scenario) -> list[str]:
    """Every deviation from the paper (or choice where it is silent) that a run of
    ``scenario`` depends on, one sentence each (README, "Parameter and design choices"
    and "The corrected controller")."""
    ctrl = scenario.controller
    out = []
    if scenario.vehicle_model.value == "derived":
        out.append("plant: the derived model (our Lagrange-d'Alembert derivation), not the printed "
                   "V-bar_m and B-bar (sign errors, missing gyroscopic terms, d/r for d/(2r))")
    out.append("J_c = m_c r^2/2 and g = 9.81 m/s^2 (not given in the paper)")
    family = ctrl.family                  # the controller's own deviations (its module)
    out += (family.deviations(ctrl) if family.deviations is not None
            else [f"variant {ctrl.variant!r} is not the paper's controller"])
    tr = scenario.trajectory
    if tr.kind.value == "circle":
        R, w = tr.keys["radius"], tr.keys["omega"]
        out.append(f"the reference: phi_d = omega_d t + pi/2 (printed: omega_d t), v_d = R omega_d "
                   f"= {R * abs(w):g} m/s (printed: sqrt(x_d^2 + y_d^2) = R), omega_d = {w:g} rad/s "
                   "(not given)")
    elif tr.kind.value == "paper_printed":
        out.append(f"omega_d = {tr.keys['omega']:g} rad/s (not given); the reference is otherwise "
                   "as printed")
    else:
        out.append(f"reference {tr.kind.value!r}: not the paper's circle")
    out.append("initial posture from q_e(0) = [-0.05, 0, pi/24] (Section 6 also lists "
               "phi(0) = 0.01, which contradicts it)")
    return out


# --------------------------------------------------------------------------- markdown
def _esc(s: str) -> str:
    return s.replace("|", "\\|")


def to_markdown(runs: list[tuple[str, dict, list[Claim]]]) -> str:
    """claims.md for one or more runs: (label, info, claims) each."""
    lines = ["# Section 6 claims of Yue et al. (2015) against the simulation", ""]
    lines.append("Runs:")
    for label, info, _ in runs:
        lines.append(f"- **{label}**: scenario `{info.get('scenario')}`, variant "
                     f"`{info.get('variant')}`, {info.get('message')}")
    lines.append("")
    for label, info, _ in runs:
        devs = info.get("deviations")
        if devs:
            lines += [f"Deviations from the paper that **{label}** depends on:", ""]
            lines += [f"- {d}" for d in devs] + [""]
    lines += ["## Verdicts", "", "| claim | " + " | ".join(l for l, _, _ in runs) + " |",
              "|---|" + "---|" * len(runs)]
    for key in STATEMENTS:
        row = [next((cl.verdict for cl in claims if cl.key == key), "-") for _, _, claims in runs]
        lines.append(f"| ({key}) | " + " | ".join(row) + " |")
    lines.append("")
    for key, text in STATEMENTS.items():
        lines += [f"## ({key}) {text}", ""]
        crits: dict[str, list[str]] = {}
        for label, _, claims in runs:
            for cl in claims:
                if cl.key == key:
                    crits.setdefault(cl.criterion, []).append(label)
        for crit, labels in crits.items():
            who = "" if len(crits) == 1 else f" ({', '.join(labels)})"
            lines.append(f"Criterion{who}: {crit}.")
            lines.append("")
        lines += ["", "| run | measured | verdict |", "|---|---|---|"]
        for label, _, claims in runs:
            for cl in claims:
                if cl.key == key:
                    lines.append(f"| {label} | {_esc(cl.measured)} | **{cl.verdict}** |")
        lines.append("")
    return "\n".join(lines)
