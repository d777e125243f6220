"""
A Monte Carlo study
===================

How robust is the corrected controller when the true vehicle is not the one it believes?
The shipped ``robust`` scenario draws the true m_p, l and J_c within +-20 % of Section 6's
values, adds sensor noise and a 30 N*m torque limit; ``wipcas mc`` runs it. Here: 50 runs
on one worker (the documented headline study is 1000 runs: 95.9 % settle).
"""

# %%
# The study
# ---------
import wipcas
from wipcas.studies import montecarlo, stats
from wipcas.studies.backends import make_backend

scenario = wipcas.load_scenario("robust")
spec = montecarlo.study_spec(scenario, n=50, seed=0)
print(spec)
backend = make_backend(workers=1)
rows, wall = montecarlo.run_study(scenario, spec, backend)
summary = stats.summarise(rows, wall, backend.name)
print(stats.summary_text(summary))

# %%
# Run i depends only on (seed, i): the first 50 runs of the 1000-run study are these 50.
# Nothing falls or diverges; the runs that do not settle end within a few cm of the
# reference, which noise keeps from staying inside the 2 cm band for the 2 s dwell.
assert summary["n"] == 50 and summary["n_fell"] == 0 and summary["n_diverged"] == 0
lo, hi = summary["success_ci95"]
assert lo <= summary["success_rate"] <= hi
assert all(rows[i] == r for i, r in enumerate(montecarlo.run_study(scenario, spec, backend)[0][:5]))

# %%
# Settle time against the varied parameters
# ------------------------------------------
import matplotlib.pyplot as plt
import numpy as np

settle = np.array([np.nan if r["settle_time_s"] is None else r["settle_time_s"] for r in rows],
                  dtype=float)
fig, axes = plt.subplots(1, len(spec.names), figsize=(10, 3.2), sharey=True)
for ax, name in zip(axes, spec.names):
    x = np.array([r[name] for r in rows], dtype=float)
    ok = ~np.isnan(settle)
    ax.plot(x[ok], settle[ok], "o", ms=4, label="settled")
    ax.plot(x[~ok], np.full((~ok).sum(), np.nanmax(settle) + 1), "x", label="not settled")
    ax.set_xlabel(name)
axes[0].set_ylabel("settle time [s]"), axes[0].legend()
fig.tight_layout()
