"""
Reproduce the paper
===================

Section 6 of Yue et al. (2015): the paper's vehicle follows a circle of radius 2 m from an
initial posture error and a tilt of 0.15 rad. This tutorial simulates both controller
variants, the law *as printed* and the *corrected* one (see the theory pages for why it
differs), and checks the paper's claims on the two runs, as ``make sim`` and
``wipcas claims`` do.
"""

# %%
# The scenario and the two runs
# -----------------------------
# ``Scenario.paper(variant)`` is Section 6's scenario. The printed variant also uses the
# printed reference (v_d = R, phi_d = omega t) and the cvodes integrator.
import wipcas

runs = {}
for variant in ("corrected", "printed"):
    scenario = wipcas.Scenario.paper(variant)
    runs[variant] = wipcas.simulate(scenario)
    m = runs[variant].metrics
    print(f"{scenario.name:16s} outcome {m['outcome']:9s} settle {m['settle_time_s']} s  "
          f"fell at {m['t_fall']} s  max|theta| {m['max_abs_theta']:.3f} rad")

# %%
# The corrected controller settles (inside 2 cm and 0.02 rad from then on, for at least the
# dwell of 2 s) at about 9 s; the printed law falls in the second second. These are the
# documented results: the tutorial fails (and so the docs build) if they change.
corrected, printed = runs["corrected"].metrics, runs["printed"].metrics
assert corrected["outcome"] == "settled" and abs(corrected["settle_time_s"] - 8.99) < 0.05
assert printed["outcome"] == "fell" and 1.0 < printed["t_fall"] < 1.3

# %%
# Figures
# -------
# ``SimResult.plot()`` gives the paper's figures 5 to 10 as matplotlib figures. Here the
# path (Fig. 5) and the tilt of the corrected run.
import matplotlib.pyplot as plt

res = runs["corrected"]
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
ax1.plot(res.columns["x"], res.columns["y"], label="vehicle")
ax1.plot(res.columns["x_d"], res.columns["y_d"], "--", label="reference")
ax1.set_xlabel("x [m]"), ax1.set_ylabel("y [m]"), ax1.axis("equal"), ax1.legend()
ax2.plot(res.t, res.columns["theta"])
ax2.plot(runs["printed"].t, runs["printed"].columns["theta"], label="printed (falls)")
ax2.set_xlabel("t [s]"), ax2.set_ylabel("theta [rad]"), ax2.legend()
fig.tight_layout()

# %%
# The claims
# ----------
# :func:`wipcas.analysis.claims.evaluate` gives each Section 6 claim a numeric criterion
# and a verdict on one run; :func:`~wipcas.analysis.claims.to_markdown` is the table
# ``wipcas claims`` writes (with the deviations from the paper each run depends on).
from wipcas.analysis import claims

table = []
for variant, res in runs.items():
    columns = res.columns
    info = {**res.metrics, "deviations": claims.deviations(res.scenario)}
    verdicts = claims.evaluate(columns, info)
    table.append((res.scenario.name, info, verdicts))
    print(variant + ": " + ", ".join(f"({c.key}) {c.verdict}" for c in verdicts))

# %%
# Claim (a), convergence of the posture error within 15 s, holds for the corrected law and
# not for the printed one (it fell):
verdict = {name: {c.key: c.verdict for c in v} for name, _, v in table}
assert verdict["paper_corrected"]["a"].startswith("holds")
assert verdict["paper_printed"]["a"].startswith("does not hold")
print(claims.to_markdown(table)[:1500])
