"""The indirect adaptive fuzzy / sliding-mode controllers of Yue et al. (2015), Section 5:
two families sharing their gains, fuzzy estimates and planner.

``printed``
    eqs (43)-(45), (54)-(56), (60), (66)-(68) and (72) exactly as printed, with
    tanh in place of sgn (Section 6).
``corrected``
    the smallest changes that make the loop work (docs, "The corrected controller"):
    certainty-equivalence signs, a single sliding surface that carries the velocity
    error, reference feed-forwards, normalised g-hat adaptation, and lambda3 < c.

The adaptive parameters (the Theta-hat vectors of (33), (34), one block of n_rules
entries each) are states of the closed-loop ODE.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from wipcas.model import exported as model
from wipcas.model.params import PARAM_NAMES
from wipcas.control.lqr import check_gain_fields
from wipcas.control.planner import PlannerGains, PlannerGainsExpr, planner, planner_rates, posture_error
from wipcas.control.registry import (ControllerFamily, ControllerStructure, FirmwareSupport,
                                     gains_view, register)


@dataclass(frozen=True)
class Gains:
    """Design gains.  Section 6 values unless stated."""

    c: float
    """Slope of the sliding surface (38), 1/s."""
    k1: float
    """Switching gain of (43) (multiplies tanh(s)), rad/s^2."""
    k2: float
    """Proportional gain on s in (43), 1/s."""
    k3: float
    """Velocity error gain of (54), 1/s."""
    k4: float
    """Yaw-rate error gain of (66), 1/s."""
    lambda1: float
    """Planner gain of (21) on v_d*y_e, 1/m^2 (the paper's sigma1)."""
    lambda2: float
    """Planner gain of (21) on sin(phi_e), 1/s (the paper's sigma2)."""
    lambda3: float
    """Planner gain of (21) on x_e, 1/s (the paper's sigma3)."""
    gamma1: float
    """Adaptation rate of f-hat_theta (44)."""
    gamma2: float
    """Adaptation rate of g-hat_theta (45)."""
    gamma3: float
    """Adaptation rate of f-hat_v (55)."""
    gamma4: float
    """Adaptation rate of g-hat_v (56)."""
    gamma5: float
    """Adaptation rate of f-hat_omega (67); not given in the paper."""
    gamma6: float
    """Adaptation rate of g-hat_omega (68); not given in the paper."""
    rho: float
    """Regularisation of 1/g-hat in (72)."""
    c_v: float
    """Corrected variant only: weight of the velocity error e_v in the sliding surface, 1/m."""
    ghat_omega0_scale: float
    """Initial estimate: g-hat_omega(0) = ghat_omega0_scale x the nominal g_omega at rest
    (every rule of Theta-hat_g_omega).  1 (the default) starts at the nominal value; the
    paper gives no Theta-hat(0).  Another value tests claim (e) from a wrong start."""

    def __post_init__(self):
        check_gain_fields(self)

    @classmethod
    def paper(cls) -> "Gains":
        """Section 6: c=2, k1=4, k2=2, k3=2, k4=1, sigma1=sigma3=2, sigma2=1, gamma1=gamma3=10,
        gamma2=gamma4=1, rho=0.001.  gamma5, gamma6 (not given) are taken equal to gamma3, gamma4."""
        return cls(c=2.0, k1=4.0, k2=2.0, k3=2.0, k4=1.0, lambda1=2.0, lambda2=1.0, lambda3=2.0,
                   gamma1=10.0, gamma2=1.0, gamma3=10.0, gamma4=1.0, gamma5=10.0, gamma6=1.0,
                   rho=1e-3, c_v=0.1, ghat_omega0_scale=1.0)

    @classmethod
    def corrected(cls) -> "Gains":
        """Section 6 gains except c = 3 > lambda3 = 2 (with c = lambda3 = 2 the loop falls at
        10.6 s; c = 2 with lambda3 = 1 settles at 18.3 s; docs/faithfulness.md)."""
        return cls(**{**cls.paper().as_dict(), "c": 3.0})

    @classmethod
    def defaults(cls, variant) -> "Gains":
        """``paper()`` for printed, ``corrected()`` for corrected."""
        v = getattr(variant, "value", variant)
        if v == "printed":
            return cls.paper()
        if v == "corrected":
            return cls.corrected()
        raise ValueError(f"Gains.defaults({v!r}): Gains are the gains of the printed and "
                         "corrected variants (registry.get(variant).default_gains())")

    def as_dict(self):
        """The gains as {field name: value}, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def planner_gains(self) -> PlannerGains:
        """The planner gains (lambda1, lambda2, lambda3) of (21)."""
        return PlannerGains(self.lambda1, self.lambda2, self.lambda3)

    def as_vector(self) -> np.ndarray:
        """The gains in GAIN_NAMES order (the tail of ``Controller.param_vector()``)."""
        return np.array([getattr(self, k) for k in GAIN_NAMES], dtype=float)


#: Gains field names, in the order they follow the nominal parameters in c.
GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Gains))

PRINTED_BLOCKS = ("Theta_f_theta", "Theta_g_theta", "Theta_f_v", "Theta_g_v",
                  "Theta_f_omega", "Theta_g_omega")
CORRECTED_BLOCKS = ("Theta_f_s", "Theta_g_s", "Theta_f_omega", "Theta_g_omega")


def _ginv(g, rho):
    """(72): 1/g replaced by g / (g^2 + rho)."""
    return g / (g**2 + rho)


def _check_c(structure: ControllerStructure, c):
    n = c.numel() if hasattr(c, "numel") else len(c)
    if n != structure.n_c:
        raise ValueError(f"controller parameter vector c: expected {structure.n_c} entries "
                         f"{structure.param_names()}, got {n}")
    return c if hasattr(c, "numel") else ca.DM(np.asarray(c, dtype=float))


def nominal_gains(structure: ControllerStructure, c) -> dict:
    """Nominal g of (16)-(18) at the upright rest state, as expressions of c (the derived
    model of the believed actuation, ``generated/wip_subsystems*.casadi``), and
    g_s = g_theta + c_v g_v."""
    c = _check_c(structure, c)
    f = model.subsystems("derived", structure.actuation)
    out = f(x=ca.DM.zeros(7), p=c[:len(PARAM_NAMES)])
    g = {k: out[k] for k in ("g_omega", "g_v", "g_theta")}
    g["g_s"] = g["g_theta"] + gains_view(structure, c).c_v * g["g_v"]
    return g


def initial_adaptive(structure: ControllerStructure, c):
    """Theta-hat(0) as an expression of c: f-hat = 0 and g-hat = the nominal gain at rest
    (every rule), so that g-hat(0) has the right sign and size (the paper does not give
    Theta-hat(0)); g-hat_omega(0) is scaled by the gain ``ghat_omega0_scale``."""
    n = structure.fuzzy.n_rules
    g = nominal_gains(structure, c)
    g_w0 = gains_view(structure, c).ghat_omega0_scale * g["g_omega"]
    if structure.variant == "printed":
        parts = [0.0, g["g_theta"], 0.0, g["g_v"], 0.0, g_w0]
    else:
        parts = [0.0, g["g_s"], 0.0, g_w0]
    return ca.vertcat(*[ca.repmat(v, n, 1) for v in parts])


def law(structure: ControllerStructure, t, y, a, ref, c):
    """Torques, adaptive-state derivative and named diagnostics of the printed or corrected
    controller.

    ``y`` is the measured state [x, y, phi, theta, v, omega, theta_dot], ``a`` the adaptive
    state, ``ref`` the reference (REF_NAMES), ``c`` the parameter vector (SX, MX entries or
    numbers).  Returns (tau[2], a_dot[n_adaptive], diag: dict name -> scalar)."""
    c = _check_c(structure, c)
    k = gains_view(structure, c)
    n = structure.fuzzy.n_rules
    X, Y, phi, th, v, w, thd = (y[i] for i in range(7))
    x_d, y_d, phi_d, v_d, w_d, v_d_dot, w_d_dot = (ref[i] for i in range(7))
    blocks = {name: a[i * n:(i + 1) * n] for i, name in enumerate(structure.blocks)}

    # planner, (19) and (21)
    x_e, y_e, phi_e = posture_error(X, Y, phi, x_d, y_d, phi_d)
    pg = PlannerGainsExpr(k.lambda1, k.lambda2, k.lambda3)
    v_c, w_c = planner(x_e, y_e, phi_e, v_d, w_d, pg)
    e_v = v - v_c
    e_w = w - w_c
    xi = structure.fuzzy.basis(ca.vertcat(th, thd))   # (31); eta = xi (same membership functions)
    eta = xi
    diag = {"x_e": x_e, "y_e": y_e, "phi_e": phi_e, "v_c": v_c, "omega_c": w_c,
            "e_v": e_v, "e_omega": e_w}

    if structure.variant == "printed":
        s = thd + k.c * th                                                 # (38)
        f_th = ca.dot(blocks["Theta_f_theta"], xi)                         # (33)
        g_th = ca.dot(blocks["Theta_g_theta"], eta)                        # (34)
        u_th = _ginv(g_th, k.rho) * (-f_th + k.c * thd - k.k1 * ca.tanh(s) - k.k2 * s)  # (43),(72)
        f_v = ca.dot(blocks["Theta_f_v"], xi)
        g_v = ca.dot(blocks["Theta_g_v"], eta)
        u_v = _ginv(g_v, k.rho) * (f_v - k.k3 * e_v)                       # (54),(72)
        tau_v = u_th + u_v                                                 # (60)
        f_w = ca.dot(blocks["Theta_f_omega"], xi)
        g_w = ca.dot(blocks["Theta_g_omega"], eta)
        tau_w = _ginv(g_w, k.rho) * (f_w - k.k4 * e_w)                     # (66),(72)
        a_dot = ca.vertcat(
            k.gamma1 * s * xi,                                             # (44)
            k.gamma2 * s * eta * u_th,                                     # (45)
            k.gamma3 * e_v * xi,                                           # (55)
            k.gamma4 * e_v * eta * u_v,                                    # (56)
            k.gamma5 * e_w * xi,                                           # (67)
            k.gamma6 * e_w * eta * tau_w,                                  # (68)
        )
        diag.update({"s": s, "u_theta": u_th, "u_v": u_v,
                     "fhat_theta": f_th, "ghat_theta": g_th, "fhat_v": f_v, "ghat_v": g_v,
                     "fhat_omega": f_w, "ghat_omega": g_w})
    else:
        gn = nominal_gains(structure, c)
        v_c_dot, w_c_dot = planner_rates(x_e, y_e, phi_e, v, w, v_d, w_d, v_d_dot, w_d_dot, pg)
        # one sliding surface carrying the velocity error (replaces (38) and (54))
        s = thd + k.c * th + k.c_v * e_v
        f_s = ca.dot(blocks["Theta_f_s"], xi)      # estimates f_theta + c_v f_v
        g_s = ca.dot(blocks["Theta_g_s"], eta)     # estimates g_theta + c_v g_v
        gs2 = gn["g_s"] ** 2
        # certainty equivalence: s' = f_s + g_s tau_v + c theta' - c_v v_c'
        tau_v = _ginv(g_s, k.rho * gs2) * (
            -f_s - k.c * thd + k.c_v * v_c_dot - k.k1 * ca.tanh(s) - k.k2 * s)
        f_w = ca.dot(blocks["Theta_f_omega"], xi)
        g_w = ca.dot(blocks["Theta_g_omega"], eta)
        gw2 = gn["g_omega"] ** 2
        tau_w = _ginv(g_w, k.rho * gw2) * (-f_w + w_c_dot - k.k4 * e_w)    # (66), corrected
        a_dot = ca.vertcat(
            k.gamma1 * s * xi,                      # (44) with the new s
            k.gamma2 * gs2 * s * eta * tau_v,       # (45), normalised
            k.gamma5 * e_w * xi,                    # (67)
            k.gamma6 * gw2 * e_w * eta * tau_w,     # (68), normalised
        )
        diag.update({"s": s, "v_c_dot": v_c_dot, "omega_c_dot": w_c_dot,
                     "fhat_s": f_s, "ghat_s": g_s, "fhat_omega": f_w, "ghat_omega": g_w})

    tau = ca.vertcat((tau_v - tau_w) / 2, (tau_v + tau_w) / 2)   # inverse of (14), (15)
    diag.update({"tau_v": tau_v, "tau_omega": tau_w})
    return tau, a_dot, diag


def composite_truth(structure: ControllerStructure, truth: dict, c) -> dict:
    """The true composite f_s = f_theta + c_v f_v, g_s = g_theta + c_v g_v that the
    corrected controller's single surface estimates (columns beside fhat_s, ghat_s)."""
    cv = gains_view(structure, c).c_v
    return {"f_s": truth["f_theta"] + cv * truth["f_v"],
            "g_s": truth["g_theta"] + cv * truth["g_v"]}


def _fuzzy_deviation(k: Gains) -> str:
    return (f"gamma5, gamma6 = {k.gamma5:g}, {k.gamma6:g} (not given); the fuzzy inputs "
            "are (theta, theta'), 25 rules; Theta-hat_f(0) = 0 and Theta-hat_g(0) = the "
            "nominal g at rest (not given)"
            + (f", with g-hat_omega(0) scaled by ghat_omega0_scale = {k.ghat_omega0_scale:g}"
               if k.ghat_omega0_scale != 1.0 else ""))


def printed_deviations(controller) -> list[str]:
    """claims.md: what the printed controller changes (only tanh for sgn)."""
    return ["tanh in place of sgn (Section 6)", _fuzzy_deviation(controller.gains)]


def corrected_deviations(controller) -> list[str]:
    """claims.md: the corrections of the corrected controller (docs, "The corrected controller")."""
    k, paper = controller.gains, Gains.paper()
    return [
        f"c = {k.c:g} (paper: {paper.c:g}); with c = lambda3 = 2 the loop falls at "
        "10.6 s (c = 2 with lambda3 = 1 settles, at 18.3 s)",
        f"a single sliding surface s = theta' + c theta + c_v e_v with c_v = {k.c_v:g} "
        "driving tau_v alone, in place of (38)+(54) and the composite (60), which with exact "
        "f, g is unstable for every positive gain (with adapting f-hat only some gains "
        "stabilise its longitudinal loop); the fuzzy systems estimate f_s, g_s",
        "certainty-equivalence signs: -f-hat - c theta' in (43) (printed: +c theta') and "
        "-f-hat + omega_c' in (66) (printed: +f-hat)",
        "normalised g-hat adaptation: gamma2, gamma6 and rho scaled by the nominal "
        "g at rest squared in (45), (68), (72)",
        "feed-forwards c_v v_c' and omega_c' (v_c', omega_c' from (21) along (20))",
        _fuzzy_deviation(k),
    ]


_COMMON_DIAG = ("x_e", "y_e", "phi_e", "v_c", "omega_c", "e_v", "e_omega")
_FIGURES = ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt")

PRINTED = register(ControllerFamily(
    name="printed",
    description="adaptive fuzzy / sliding-mode controller of Yue et al. (2015) as printed",
    gains=Gains, default_gains=Gains.paper, law=law,
    adaptive_blocks=PRINTED_BLOCKS, initial_adaptive=initial_adaptive,
    used_gains=tuple(k for k in GAIN_NAMES if k not in ("c_v", "ghat_omega0_scale")),
    diagnostics=_COMMON_DIAG + ("s", "u_theta", "u_v", "fhat_theta", "ghat_theta", "fhat_v",
                                "ghat_v", "fhat_omega", "ghat_omega", "tau_v", "tau_omega"),
    figures=_FIGURES + ("fig9_fv_gv", "fig10_fw_gw", "fig_torques"),
    claims=("a", "b", "c", "d", "e", "fig5", "fig7"),
    deviations=printed_deviations,
    tuning=None,
    tuning_note="'printed' cannot be tuned; its yaw law (66)+(67) with the planner (21) is "
                "unstable for every positive gain (constant term -Gamma5 lambda1 v_d^2 < 0; "
                "derive/composite.py), whatever its longitudinal gains",
    paper_trajectory="paper_printed",
    # the printed loop turns violent before it falls: fixed-step RK4 at 10 ms would put
    # the fall 40 ms early (1.09 s instead of 1.13 s), so it runs on cvodes
    paper_integrator="cvodes",
))

CORRECTED = register(ControllerFamily(
    name="corrected",
    description="the corrected adaptive fuzzy / sliding-mode controller (single surface)",
    gains=Gains, default_gains=Gains.corrected, law=law,
    adaptive_blocks=CORRECTED_BLOCKS, initial_adaptive=initial_adaptive,
    used_gains=tuple(k for k in GAIN_NAMES if k not in ("k3", "gamma3", "gamma4",
                                                        "ghat_omega0_scale")),
    diagnostics=_COMMON_DIAG + ("s", "v_c_dot", "omega_c_dot", "fhat_s", "ghat_s",
                                "fhat_omega", "ghat_omega", "tau_v", "tau_omega"),
    truth_columns=composite_truth,
    figures=_FIGURES + ("fig9_fs_gs", "fig10_fw_gw", "fig_torques"),
    claims=("a", "b", "c", "d_s", "e", "fig5", "fig7"),
    deviations=corrected_deviations,
    tuning="pole_placement",
    firmware=FirmwareSupport(
        description=(
            "wip_controller_step{suf}: one sample of the corrected adaptive fuzzy / sliding-mode",
            "controller of Yue et al. (2015) (wipcas.controllers.law): planner (19), (21),",
            "{n_blocks} fuzzy blocks x {n_rules} rules, and one explicit-Euler step "
            "a_next = a + dt*a_dot."),
        init_description=("  f-hat = 0, g-hat = nominal g at the upright rest state (every rule).",),
    ),
))
