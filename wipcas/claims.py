"""The claims of Section 6's text, checked against one run.

Each claim gets an explicit, numeric criterion (written into ``claims.md``),
what the run measured, and a verdict: ``holds``, ``does not hold``,
``not applicable (fell)`` or ``not applicable (run too short)``.

The corrected controller does not estimate f_v, g_v (nor f_theta, g_theta)
separately: its single sliding surface s = theta' + c theta + c_v e_v needs the
composite f_s = f_theta + c_v f_v and g_s = g_theta + c_v g_v, so claim (d) is
checked on (fhat_s, ghat_s) for that variant -- the table says which.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HOLDS, FAILS = "holds", "does not hold"
NA_FELL, NA_SHORT = "not applicable (fell)", "not applicable (run too short)"

# criteria parameters
A_T, A_POS, A_ANG = 15.0, 0.02, 0.02
B_WIN, B_NEIGH, B_RATIO = (2.0, 3.0), ((1.0, 2.0), (3.0, 4.0)), 2.0
C_T, C_TH, C_THD = 5.0, 0.02, 0.05
D_T, D_BAND = 5.0, 0.10
E_T, E_DISAGREE, E_GROWTH = 5.0, 0.05, 1.1

STATEMENTS = {
    "a": "The tracking errors x_e, y_e and phi_e converge to zero within 15 s (Fig. 6).",
    "b": "An abrupt change occurs in the velocity response at about 2.5 s (Fig. 7).",
    "c": "theta and theta_dot converge rapidly to zero (Fig. 8).",
    "d": "fhat_v, ghat_v and fhat_omega converge to their true values within a compact "
         "set in 5 s (Figs. 9, 10).",
    "e": "ghat_omega does not agree well with the true g_omega, but its error converges "
         "to a compact set (stays bounded) (Fig. 10).",
}


@dataclass(frozen=True)
class Claim:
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


def evaluate(columns: dict, info: dict) -> list[Claim]:
    """Claims (a)-(e) for one run.  ``columns`` as in SimResult.columns (or read back
    from trajectory.csv); ``info`` needs ``variant``, ``fell``, ``t_fall``."""
    c = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
    t = c["t"]
    t_last = float(t[-1])
    fell = bool(info.get("fell"))
    fell_note = (f"the vehicle fell at t = {info.get('t_fall'):.3f} s" if fell and
                 info.get("t_fall") is not None else "the run stopped early")
    corrected = "fhat_s" in c
    out = []

    def na(key, crit, need_t):
        if fell:
            out.append(Claim(key, STATEMENTS[key], crit, fell_note + "; no data after it", NA_FELL))
            return True
        if t_last < need_t:
            out.append(Claim(key, STATEMENTS[key], crit,
                             f"run ends at t = {t_last:g} s < {need_t:g} s", NA_SHORT))
            return True
        return False

    # (a) ------------------------------------------------------------------
    crit = (f"max over {A_T:g} s <= t <= t_end of |x_e|, |y_e| < {A_POS} m and of "
            f"|phi_e| < {A_ANG} rad (the run must reach t >= {A_T:g} s without falling)")
    if not na("a", crit, A_T):
        m = {k: _maxabs(_window(t, c[k], A_T)) for k in ("x_e", "y_e", "phi_e")}
        ok = m["x_e"] < A_POS and m["y_e"] < A_POS and m["phi_e"] < A_ANG
        meas = (f"for t >= {A_T:g} s: max|x_e| = {m['x_e']:.2e} m, max|y_e| = {m['y_e']:.2e} m, "
                f"max|phi_e| = {m['phi_e']:.2e} rad")
        out.append(Claim("a", STATEMENTS["a"], crit, meas, HOLDS if ok else FAILS))

    # (b) ------------------------------------------------------------------
    crit = (f"with a = |dv/dt| (central differences of v on the output grid): "
            f"max a over {B_WIN[0]:g}-{B_WIN[1]:g} s > {B_RATIO:g} x max a over the "
            f"neighbouring windows {B_NEIGH[0][0]:g}-{B_NEIGH[0][1]:g} s and "
            f"{B_NEIGH[1][0]:g}-{B_NEIGH[1][1]:g} s (a kink standing out from its "
            "surroundings, not a smooth oscillation)")
    if not na("b", crit, B_NEIGH[1][1]):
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
                f"{a_out:.3f} m/s^2 in the neighbouring windows (ratio {a_in / a_out:.2f}); "
                f"largest |dv/dt| for t >= 1 s is at t = {t_glob:.2f} s")
        out.append(Claim("b", STATEMENTS["b"], crit, meas, HOLDS if ok else FAILS))

    # (c) ------------------------------------------------------------------
    crit = (f"there is a time <= {C_T:g} s from which |theta| < {C_TH} rad and "
            f"|theta_dot| < {C_THD} rad/s hold to the end of the run")
    if not na("c", crit, C_T):
        from .metrics import settle_time
        ok_mask = (np.abs(c["theta"]) < C_TH) & (np.abs(c["theta_dot"]) < C_THD)
        ts = settle_time(t, ok_mask)
        ok = ts is not None and ts <= C_T
        meas = (("never settles in the band" if ts is None else f"in the band from t = {ts:.2f} s")
                + f"; max|theta| = {_maxabs(c['theta']):.3f} rad, "
                f"max|theta_dot| = {_maxabs(c['theta_dot']):.3f} rad/s, "
                f"final |theta| = {abs(c['theta'][-1]):.1e} rad")
        out.append(Claim("c", STATEMENTS["c"], crit, meas, HOLDS if ok else FAILS))

    # (d) ------------------------------------------------------------------
    pairs = ([("fhat_s", "f_s"), ("ghat_s", "g_s"), ("fhat_omega", "f_omega")] if corrected
             else [("fhat_v", "f_v"), ("ghat_v", "g_v"), ("fhat_omega", "f_omega")])
    crit = (f"for each estimate, max over t >= {D_T:g} s of |estimate - true| <= "
            f"{D_BAND:.0%} of max over the run of |true|"
            + ("; corrected variant: fhat_v, ghat_v are not estimated, the composite "
               "fhat_s, ghat_s (f_s = f_theta + c_v f_v, g_s = g_theta + c_v g_v) "
               "are checked instead" if corrected else ""))
    if not na("d", crit, D_T + 1.0):
        parts, ok = [], True
        for est, true in pairs:
            err = _maxabs(_window(t, c[est] - c[true], D_T))
            band = D_BAND * _maxabs(c[true])
            good = err <= band
            ok &= good
            parts.append(f"{est}: max err {err:.3g} vs band {band:.3g} "
                         f"({'in' if good else 'OUT'})")
        out.append(Claim("d", STATEMENTS["d"], crit, "; ".join(parts), HOLDS if ok else FAILS))

    # (e) ------------------------------------------------------------------
    crit = (f"e = ghat_omega - g_omega. 'Does not agree well': mean |e|/|g_omega| over the last "
            f"quarter of the run > {E_DISAGREE:.0%}.  'Bounded': e finite throughout and max|e| "
            f"over the last quarter <= {E_GROWTH:g} x max|e| over [{E_T:g} s, start of the last "
            "quarter] (not growing).  Holds if both")
    if not na("e", crit, 2 * E_T):
        e = c["ghat_omega"] - c["g_omega"]
        tq = t[0] + 0.75 * (t_last - t[0])
        rel = float(np.mean(np.abs(_window(t, e, tq)) / np.abs(_window(t, c["g_omega"], tq))))
        late, mid = _maxabs(_window(t, e, tq)), _maxabs(_window(t, e, E_T, tq))
        finite = bool(np.all(np.isfinite(e)))
        disagree, bounded = rel > E_DISAGREE, finite and late <= E_GROWTH * mid
        meas = (f"mean relative error over t >= {tq:.1f} s = {rel:.1%} "
                f"({'disagrees' if disagree else 'agrees well'}); max|e| = {mid:.3g} on "
                f"[{E_T:g}, {tq:.1f}] s and {late:.3g} after ({'bounded' if bounded else 'GROWING'})")
        out.append(Claim("e", STATEMENTS["e"], crit, meas,
                         HOLDS if (disagree and bounded) else FAILS))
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
    if any(info.get("variant") == "corrected" for _, info, _ in runs):
        lines += ["Note: the corrected controller estimates the composite f_s = f_theta + c_v f_v "
                  "and g_s = g_theta + c_v g_v rather than f_v and g_v, so claim (d) is checked "
                  "on fhat_s and ghat_s for that variant.", ""]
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
