"""printed, corrected and lqr -- and the scenario's own variant if it is another registered
family -- side by side on one scenario (``wipcas compare``).

    scenarios = variant_scenarios(scenario)        # {variant: Scenario}
    rows = {v: row(simulate(sc)) for v, sc in ...} # comparison.json "runs"
    comparison_markdown(scenario, rows), comparison_figure(results)

Every variant runs the scenario's vehicle, reference, initial state, simulation
options, nominal parameters, believed actuation and torque limit.  The scenario's
own variant keeps the scenario's gains; the other variants use their defaults
(``Gains.paper()`` for printed, ``Gains.corrected()``, ``LqrGains.defaults()``) on the
paper's vehicle, and gains designed by ``wipcas.design.tune`` on any other (:func:`variant_gains`).
A family that cannot be tuned (printed, or a plug-in without ``tuning``) keeps its
defaults there.  The printed controller therefore runs the scenario's reference here, not
the printed one of ``scenarios/paper_printed.toml``.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from matplotlib.figure import Figure

from wipcas.control import registry
from wipcas.control.controllers import Controller, default_gains
from wipcas.sim.metrics import settle_criterion
from wipcas.model.params import Params
from wipcas.sim.scenario import Scenario

#: the families every comparison runs (the scenario's own is added if it is another)
VARIANTS = ("printed", "corrected", "lqr")
COLORS = {"printed": "tab:red", "corrected": "tab:blue", "lqr": "tab:green"}


def variants(scenario: Scenario) -> tuple[str, ...]:
    """The variants compared on ``scenario``: VARIANTS, then the scenario's own if it is
    another registered family (a plug-in)."""
    own = scenario.controller.variant
    return VARIANTS + (() if own in VARIANTS else (own,))


def variant_gains(scenario: Scenario) -> dict[str, tuple[object, str]]:
    """{variant: (gains, where they come from)}.  The scenario's own variant keeps its gains.
    On the paper's vehicle the others use their defaults; on any other vehicle the Section 6
    gains do not carry over, so a family with a tuning method (corrected, lqr) gets gains
    designed by ``wipcas.design.tune`` for it (one without, such as printed, keeps its
    defaults, which the output says)."""
    from wipcas.design import tune
    ctrl = scenario.controller
    paper = scenario.vehicle == Params.paper()
    out = {}
    for v in variants(scenario):
        family = registry.get(v)
        if ctrl.variant == v:
            out[v] = (ctrl.gains, "the scenario's")
        elif paper or family.tuning is None:
            out[v] = (default_gains(v), "the defaults" if paper else
                      f"the defaults ({v} cannot be tuned; not the paper's vehicle)")
        else:
            out[v] = (tune.design_for(scenario, variant=v).gains, "tuned (wipcas tune)")
    return out


def variant_scenarios(scenario: Scenario) -> dict[str, Scenario]:
    """The scenario once per compared variant (printed, corrected, lqr), name
    ``<scenario>_<variant>``: the same vehicle, reference, nominal parameters, believed
    actuation and torque limit; the gains of :func:`variant_gains`."""
    out = {}
    ctrl = scenario.controller
    chosen = variant_gains(scenario)
    for v in variants(scenario):
        gains, _ = chosen[v]
        c = Controller.build(v, ctrl.nominal, gains, ctrl.fuzzy, ctrl.actuation, ctrl.torque_limit)
        out[v] = dataclasses.replace(scenario, controller=c, name=f"{scenario.name}_{v}")
    return out


def effort(t, tau_l, tau_r) -> float:
    """Control effort: the integral of tau_l^2 + tau_r^2 over the run (trapezoid), N^2 m^2 s."""
    y = np.asarray(tau_l, dtype=float) ** 2 + np.asarray(tau_r, dtype=float) ** 2
    t = np.asarray(t, dtype=float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def row(result) -> dict:
    """The comparison columns of one run."""
    m = result.metrics
    c = result.columns
    pk = m["peak_torque"]
    return {
        "outcome": m["outcome"],
        "message": m["message"],
        "t_fall_s": m["t_fall"],
        "settle_time_s": m["settle_time_s"],
        "max_abs_theta_rad": m["max_abs_theta"],
        "peak_torque_Nm": max(v for v in (pk["left"], pk["right"]) if v is not None)
        if any(v is not None for v in pk.values()) else None,
        "effort_N2m2s": effort(result.t, c["tau_l"], c["tau_r"]),
        "t_last_s": m["t_last_s"],
        "final_errors": m["final_errors"],
        "final_theta_rad": m["final_theta"],
    }


def _fmt(x, f):
    return "-" if x is None else format(x, f)


def eng(x, digits: int = 3) -> str:
    """``x`` in engineering notation with ``digits`` significant digits: 0.0133 -> "13.3e-3",
    1.2e4 -> "12.0e3", 21.6 -> "21.6"; an exponent is a multiple of 3 (issue 20: a fixed
    ".1f" printed every small effort as 0.0)."""
    import math
    if x is None:
        return "-"
    x = float(x)
    if x == 0 or not math.isfinite(x):
        return format(x, "g")
    e3 = 3 * math.floor(math.log10(abs(x)) / 3)
    m = x / 10 ** e3
    decimals = max(digits - 1 - int(math.floor(math.log10(abs(m)))), 0)
    text = f"{m:.{decimals}f}"
    if abs(float(text)) >= 1000:          # rounding carried into the next group: 999.96 -> 1.00e3
        e3 += 3
        m = x / 10 ** e3
        text = f"{m:.{digits - 1}f}"
    return text if e3 == 0 else f"{text}e{e3}"


def comparison_markdown(scenario: Scenario, rows: dict, mc: dict | None = None) -> str:
    """``comparison.md`` of ``wipcas compare``: the scenario, the gains each variant used and
    where they came from, and one table row per variant of ``rows`` (variant -> metrics);
    ``mc`` (variant -> study summary) adds each variant's Monte Carlo success rate."""
    lines = [f"# Controller comparison on `{scenario.name}`", "",
             f"Vehicle: {scenario.vehicle_model.value} model, actuation "
             f"`{scenario.actuation.value}`; controller nominal parameters "
             f"{'= the vehicle' if scenario.controller.nominal == scenario.vehicle else '!= the vehicle (mismatch)'}; "
             f"reference `{scenario.trajectory.kind.value}` {dict(scenario.trajectory.keys)}; "
             f"t_end = {scenario.sim.t_end:g} s; torque limit "
             f"{scenario.controller.torque_limit:g} N m.", "",
             "Gains: " + "; ".join(f"`{v}` {src}" for v, (_, src) in variant_gains(scenario).items())
             + f". Settle: {settle_criterion(scenario.sim.settle_dwell_s)}. Effort: the integral of tau_l^2 + tau_r^2 over "
             "the run (until the fall if it fell). Final errors at the end of the run (or the fall).",
             ""]
    head = ["variant", "outcome", "settle [s]", "max abs theta [rad]", "peak torque [N m]",
            "effort [N^2 m^2 s]", "final x_e [m]", "final y_e [m]", "final phi_e [rad]"]
    if mc:
        head.append("MC success rate (95 % CI)")
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v, r in rows.items():
        out = r["outcome"] + (f" at {r['t_fall_s']:.2f} s" if r["outcome"] == "fell" else "")
        fe = r["final_errors"]
        cells = [v, out, _fmt(r["settle_time_s"], ".2f"), _fmt(r["max_abs_theta_rad"], ".3f"),
                 _fmt(r["peak_torque_Nm"], ".2f"), eng(r["effort_N2m2s"]),
                 _fmt(fe["x_e"], ".1e"), _fmt(fe["y_e"], ".1e"), _fmt(fe["phi_e"], ".1e")]
        if mc:
            s = mc[v]
            cells.append(f"{100 * s['success_rate']:.0f} % ({100 * s['success_ci95'][0]:.0f}-"
                         f"{100 * s['success_ci95'][1]:.0f} %) of {s['n']}")
        lines.append("| " + " | ".join(cells) + " |")
    if mc:
        lines += ["", "Monte Carlo: the scenario's [montecarlo] section, the same sampled runs "
                  "(seed) for every variant; success = outcome settled."]
    lines.append("")
    return "\n".join(lines)


def comparison_figure(results: dict, name: str) -> Figure:
    """theta(t), the position error |(x_e, y_e)| and phi_e of every variant."""
    fig = Figure(figsize=(8, 8))
    axes = fig.subplots(3, 1, sharex=True)
    for v, res in results.items():
        c, t = res.columns, res.t
        kw = dict(color=COLORS.get(v), lw=1.2, label=v + (f" (fell at {res.t_fall:.2f} s)"
                                                          if res.fell else ""))
        axes[0].plot(t, c["theta"], **kw)
        axes[1].plot(t, np.hypot(c["x_e"], c["y_e"]), **kw)
        axes[2].plot(t, c["phi_e"], **kw)
        if res.fell:
            for ax, y in zip(axes, (c["theta"], np.hypot(c["x_e"], c["y_e"]), c["phi_e"])):
                ax.plot(t[-1], y[-1], "x", color=COLORS.get(v), ms=8)
    axes[0].set_ylabel("theta [rad]")
    axes[1].set_ylabel("|(x_e, y_e)| [m]")
    axes[2].set_ylabel("phi_e [rad]")
    axes[2].set_xlabel("t [s]")
    axes[0].set_ylim(-0.4, 0.4)
    axes[1].set_yscale("log")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    names = list(results)
    which = ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else "".join(names)
    fig.suptitle(f"{which} on {name}: tilt and tracking errors", fontsize=10)
    fig.tight_layout()
    return fig


def compare(scenario: Scenario) -> dict[str, dict]:
    """Every controller variant on ``scenario`` (as ``wipcas compare``, without Monte Carlo):
    {variant: row} with outcome, settle time (s), max |theta| (rad), peak torque (N m), effort
    (N^2 m^2 s) and final errors; gains as :func:`variant_gains` chooses them.

        import wipcas, wipcas.compare
        rows = wipcas.compare.compare(wipcas.Scenario.paper())
    """
    from wipcas.sim.run import simulate
    return {v: row(simulate(sc)) for v, sc in variant_scenarios(scenario).items()}
