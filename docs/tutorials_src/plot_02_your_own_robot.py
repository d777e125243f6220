"""
Your own robot: from parameters to firmware
===========================================

A small desktop balancing robot, about half a kilogram with 6 cm to the centre of mass
(``scenarios/vehicles/desktop.toml`` has the same numbers). Section 6's gains do not carry
over to it, so: parameters -> a scenario -> gains from :mod:`wipcas.design.tune` -> a
verification run -> the firmware C of :mod:`wipcas.cgen` in a directory.
"""

# %%
# The vehicle and the scenario
# ----------------------------
# :class:`wipcas.Params` holds the physical parameters in SI units (the field docstrings say
# what each inertia includes). The motors are mounted on the body (``actuation = "body"``:
# a vehicle other than the paper's must say which). The reference is a straight line at
# 0.3 m/s for 10 s.
import dataclasses

import wipcas
from wipcas.sim.scenario import SimOptions

robot = wipcas.Params(m_p=0.35, m_c=0.1, m_w=0.025, J_w=1.45e-5, J_phi=6.2e-4, J_c=2e-5,
                      r=0.034, l=0.06, d=0.11, g=9.81)
start = wipcas.Scenario.paper(
    vehicle=robot, gains="defaults", name="desktop",
    actuation="body",          # the motors' stators sit on the chassis, as on any real robot
    trajectory=wipcas.make_trajectory("line", speed=0.3, heading=0.0),
    sim=SimOptions(t_end=10.0))
print("Section 6 gains on this robot:", wipcas.simulate(start).metrics["outcome"])

# %%
# Gains designed for it
# ---------------------
# :func:`wipcas.design.tune.design_for` linearises the controller's nominal model about
# upright motion and places the closed-loop poles relative to the pendulum's unstable pole
# omega_0 (``wipcas tune`` does the same and then verifies by simulation).
from wipcas.design import tune

design = tune.design_for(start)
print(f"omega_0 = {design.linearisation.omega0:.2f} 1/s")
print("requested poles:", tune.format_poles(design.requested_all()))
print("predicted poles:", tune.format_poles(tune.closed_loop_poles(
    tune.tuned_scenario(start, design.gains).controller, design.v_ref)))
tuned = dataclasses.replace(tune.tuned_scenario(start, design.gains), name="desktop_tuned")
result = wipcas.simulate(tuned)
m = result.metrics
print(f"tuned: {m['outcome']}, settle {m['settle_time_s']} s, peak torque {max(m['peak_torque'].values()):.4f} N*m")
assert m["outcome"] == "settled"

# %%
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(6, 3.2))
ax.plot(result.t, result.columns["theta"], label="theta [rad]")
ax.plot(result.t, result.columns["x"] - result.columns["x_d"], label="x - x_d [m]")
ax.set_xlabel("t [s]"), ax.legend(), fig.tight_layout()

# %%
# The firmware
# ------------
# :func:`wipcas.cgen.config.firmware_config` validates the run-time configuration against
# the ranges the firmware checks (a torque limit is required: no default);
# :func:`wipcas.cgen.firmware.write_kit` writes the C, as ``wipcas codegen`` does.
import tempfile
from pathlib import Path

from wipcas.cgen.config import firmware_config
from wipcas.cgen.firmware import write_kit

cfg = firmware_config(tuned, tau_max=0.1)
with tempfile.TemporaryDirectory() as tmp:
    files = write_kit(Path(tmp), tuned, cfg, "docs tutorial: write_kit(desktop_tuned)")
    for f in sorted(files):
        print(f"{f.name:32s} {f.stat().st_size:7d} bytes")
    config_c = Path(tmp) / "wip_config_desktop_tuned.c"
    print(config_c.read_text())

# %%
# ``wip_config_desktop_tuned.c`` is the only file that depends on the vehicle: the controller
# C is the same for every vehicle of one controller structure. The firmware guide
# (``wipcas.cgen.firmware_guide()``, the *Firmware* page) describes the API.
