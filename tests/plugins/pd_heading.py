"""A controller family defined outside the wipcas package (docs/controllers.md): a PD
balance law on theta/theta_dot with a velocity loop, and a heading loop on the planner's
omega error.  No adaptive state.  Importing this module registers the family
``pd_heading``; the CLI imports it when ``WIPCAS_PLUGINS=pd_heading`` (and the module is
on PYTHONPATH).

Law (y = [x, y, phi, theta, v, omega, theta_dot] measured, ref = REF_NAMES)::

    x_e, y_e, phi_e = (19);  v_c, omega_c = (21);  omega_c' from (21) along (20)
    tau_v     = k_theta theta + k_theta_dot theta_dot + k_v (v - v_c)
    tau_omega = k_omega (omega_c - omega) + k_omega_ff omega_c'
    tau_l, tau_r = (tau_v - tau_omega)/2, (tau_v + tau_omega)/2

Gains (hand-tuned once for the paper vehicle, PdGains.defaults()): the longitudinal
gains place the poles of the linearised (v, theta, theta_dot) loop near -1, -2, -3.5
1/s (wipcas.control.lqr.linearisation gives v' = -1.248 theta + 0.1025 tau_v,
theta_dot' = 9.151 theta - 0.0848 tau_v), rounded to k_theta = 250 N m/rad,
k_theta_dot = 85 N m s/rad, k_v = 8 N m s/m; omega' = 0.667 tau_omega, so k_omega = 3 N m s
puts the yaw-rate pole at -2 1/s and k_omega_ff = 1.5 N m s^2 = 1/0.667 cancels the
planner's omega_c'.  The planner (21) must be slower than the velocity loop (pole -1):
with the paper's sigma = 2, 1, 2 the loop keeps balancing but x_e, phi_e oscillate with
amplitude 0.4 m, 0.4 rad; lambda1 = 0.5 1/m^2, lambda2 = 1 1/s, lambda3 = 0.5 1/s
settle it (Scenario.paper("pd_heading"): settled at 10.99 s, max |theta| = 0.15 rad at
t = 0, peak wheel torque 16.3 N m; docs/controllers.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import casadi as ca

from wipcas.control.planner import PlannerGainsExpr, planner, planner_rates, posture_error
from wipcas.control.registry import ControllerFamily, gains_view, register


@dataclass(frozen=True)
class PdGains:
    """Gains of the PD balance / heading controller.  All finite and > 0."""

    k_theta: float
    """Tilt gain, N m/rad (total wheel torque tau_v per rad of theta)."""
    k_theta_dot: float
    """Tilt-rate gain, N m s/rad."""
    k_v: float
    """Velocity-loop gain on v - v_c, N m s/m."""
    k_omega: float
    """Yaw-rate gain on omega_c - omega, N m s/rad."""
    k_omega_ff: float
    """Feed-forward of the planner's omega_c', N m s^2/rad."""
    lambda1: float
    """Planner gain of (21) on v_d*y_e, 1/m^2."""
    lambda2: float
    """Planner gain of (21) on sin(phi_e), 1/s."""
    lambda3: float
    """Planner gain of (21) on x_e, 1/s."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"controller.{f.name} = {v!r}: must be a finite number > 0")
            object.__setattr__(self, f.name, float(v))

    @classmethod
    def defaults(cls) -> "PdGains":
        """The hand-tuned gains for the paper vehicle (module docstring)."""
        return cls(k_theta=250.0, k_theta_dot=85.0, k_v=8.0, k_omega=3.0, k_omega_ff=1.5,
                   lambda1=0.5, lambda2=1.0, lambda3=0.5)


def law(structure, t, y, a, ref, c):
    """(tau[2], a_dot[0], diag) of the PD balance / heading controller, in CasADi SX."""
    k = gains_view(structure, c)
    X, Y, phi, th, v, w, thd = (y[i] for i in range(7))
    x_d, y_d, phi_d, v_d, w_d, v_d_dot, w_d_dot = (ref[i] for i in range(7))
    pg = PlannerGainsExpr(k.lambda1, k.lambda2, k.lambda3)
    x_e, y_e, phi_e = posture_error(X, Y, phi, x_d, y_d, phi_d)           # (19)
    v_c, w_c = planner(x_e, y_e, phi_e, v_d, w_d, pg)                      # (21)
    _, w_c_dot = planner_rates(x_e, y_e, phi_e, v, w, v_d, w_d, v_d_dot, w_d_dot, pg)
    tau_v = k.k_theta * th + k.k_theta_dot * thd + k.k_v * (v - v_c)
    tau_w = k.k_omega * (w_c - w) + k.k_omega_ff * w_c_dot
    tau = ca.vertcat((tau_v - tau_w) / 2, (tau_v + tau_w) / 2)
    diag = {"x_e": x_e, "y_e": y_e, "phi_e": phi_e, "v_c": v_c, "omega_c": w_c,
            "e_v": v - v_c, "e_omega": w - w_c, "omega_c_dot": w_c_dot,
            "tau_v": tau_v, "tau_omega": tau_w}
    return tau, ca.DM.zeros(0, 1), diag


PD_HEADING = register(ControllerFamily(
    name="pd_heading",
    description="PD balance on theta/theta_dot + velocity loop + heading loop (a plug-in example)",
    gains=PdGains, default_gains=PdGains.defaults, law=law,
    portable_gains=False,
    diagnostics=("x_e", "y_e", "phi_e", "v_c", "omega_c", "e_v", "e_omega", "omega_c_dot",
                 "tau_v", "tau_omega"),
    figures=("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig_torques"),
    claims=("a", "c", "fig5", "fig7"),
    deviations=lambda controller: ["a PD balance / heading controller (plug-in pd_heading), "
                                   "not the paper's adaptive fuzzy controller"],
), replace=True)
