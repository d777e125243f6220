"""Indirect adaptive fuzzy / sliding-mode controllers of Yue et al. (2015), Section 5.

Three variants; the first two are the paper's, CasADi SX expressions whose adaptive
parameters are states of the closed-loop ODE:

``printed``
    eqs (43)-(45), (54)-(56), (60), (66)-(68) and (72) exactly as printed, with
    tanh in place of sgn (Section 6).
``corrected``
    the smallest changes that make the loop work (see README, "The corrected
    controller"): certainty-equivalence signs, a single sliding surface that
    carries the velocity error, reference feed-forwards, normalised g-hat
    adaptation, and lambda3 < c.
``lqr``
    a baseline that is not in the paper: the planner (21) and an LQR inner loop on the
    linearised derived model (``wipcas.control.lqr``); no adaptive state.

The law is parameterised (docs/core.md)::

    tau, a_dot, diag = law(structure, t, y, a, ref, c)
    a0 = initial_adaptive(structure, c)

with ``y`` the measured state, ``a`` the adaptive state, ``ref`` the reference vector of
``wipcas.control.trajectory.REF_NAMES`` and ``c = [nominal Params (PARAM_NAMES order), gains
(Gains field order)]`` (``Controller.param_vector()``).  ``structure`` (variant, believed
actuation, fuzzy system) fixes the graph; nothing a user may vary is a constant in it.
``Controller.law(t, x, a, ref)`` substitutes the controller's numeric ``c``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from wipcas.model import exported as model
from wipcas.model.exported import Actuation
from wipcas.control.fuzzy import FuzzySystem
from wipcas.base.options import Option
from wipcas.base import validation
from wipcas.model.params import PARAM_NAMES, Params
from wipcas.control import lqr
from wipcas.control.lqr import LQR_GAIN_NAMES, LqrGains, check_gain_fields
from wipcas.control.planner import (PlannerGains, PlannerGainsExpr, planner, planner_rates,
                                    posture_error)


class ControllerVariant(Option):
    PRINTED = "printed"
    CORRECTED = "corrected"
    LQR = "lqr"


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
        """Section 6 gains except c = 3 > lambda3 = 2 (with c = lambda3 = 2 the loop settles
        only after about 18 s; see README)."""
        return cls(**{**cls.paper().as_dict(), "c": 3.0})

    @classmethod
    def defaults(cls, variant) -> "Gains":
        variant = ControllerVariant.parse(variant, "controller.variant")
        if variant is ControllerVariant.LQR:
            raise ValueError("Gains.defaults: the lqr variant has LqrGains (gains_class(variant))")
        return cls.paper() if variant is ControllerVariant.PRINTED else cls.corrected()

    def as_dict(self):
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def planner_gains(self) -> PlannerGains:
        return PlannerGains(self.lambda1, self.lambda2, self.lambda3)

    def as_vector(self) -> np.ndarray:
        """The gains in GAIN_NAMES order (the tail of ``Controller.param_vector()``)."""
        return np.array([getattr(self, k) for k in GAIN_NAMES], dtype=float)


#: Gains field names, in the order they follow the nominal parameters in c.
GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Gains))


def gains_class(variant):
    """The gains dataclass of a variant: ``Gains`` (printed, corrected) or ``LqrGains``."""
    variant = ControllerVariant.parse(variant, "controller.variant")
    return LqrGains if variant is ControllerVariant.LQR else Gains


def default_gains(variant):
    """The default gains of a variant (``Gains.defaults`` or ``LqrGains.defaults``)."""
    return gains_class(variant).defaults(variant)


# names of the adaptive parameter vectors, in the order they are stacked in a
ADAPTIVE_BLOCKS = {
    ControllerVariant.PRINTED: ("Theta_f_theta", "Theta_g_theta", "Theta_f_v", "Theta_g_v",
                                "Theta_f_omega", "Theta_g_omega"),
    ControllerVariant.CORRECTED: ("Theta_f_s", "Theta_g_s", "Theta_f_omega", "Theta_g_omega"),
    ControllerVariant.LQR: (),
}


def _ginv(g, rho):
    """(72): 1/g replaced by g / (g^2 + rho)."""
    return g / (g**2 + rho)


@dataclass(frozen=True)
class ControllerStructure:
    """What fixes the graph of the law: the variant, the actuation the controller believes
    and its fuzzy system.  Hashable; everything numeric is in the parameter vector c."""

    variant: ControllerVariant
    actuation: Actuation
    fuzzy: FuzzySystem

    @property
    def blocks(self) -> tuple[str, ...]:
        return ADAPTIVE_BLOCKS[self.variant]

    @property
    def n_adaptive(self) -> int:
        return len(self.blocks) * self.fuzzy.n_rules

    @property
    def n_c(self) -> int:
        """Length of the parameter vector c."""
        return len(self.param_names())

    def param_names(self) -> list[str]:
        """Names of c: nominal parameters, the variant's gains, and for lqr the entries of
        the design matrices K and N (``wipcas.control.lqr``)."""
        if self.variant is ControllerVariant.LQR:
            return ([f"nominal.{k}" for k in PARAM_NAMES] + list(LQR_GAIN_NAMES)
                    + list(lqr.K_NAMES) + list(lqr.N_NAMES))
        return [f"nominal.{k}" for k in PARAM_NAMES] + list(GAIN_NAMES)


class _SymGains:
    """Gains read from the parameter vector c (SX, MX or DM entries), by field name."""

    def __init__(self, c):
        off = len(PARAM_NAMES)
        for i, name in enumerate(GAIN_NAMES):
            setattr(self, name, c[off + i])

    def planner_gains(self):
        return PlannerGainsExpr(self.lambda1, self.lambda2, self.lambda3)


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
    g["g_s"] = g["g_theta"] + _SymGains(c).c_v * g["g_v"]
    return g


def initial_adaptive(structure: ControllerStructure, c):
    """Theta-hat(0) as an expression of c: f-hat = 0 and g-hat = the nominal gain at rest
    (every rule), so that g-hat(0) has the right sign and size (the paper does not give
    Theta-hat(0)); g-hat_omega(0) is scaled by the gain ``ghat_omega0_scale``."""
    n = structure.fuzzy.n_rules
    if structure.variant is ControllerVariant.LQR:
        return ca.DM.zeros(0, 1)
    g = nominal_gains(structure, c)
    g_w0 = _SymGains(c).ghat_omega0_scale * g["g_omega"]
    if structure.variant is ControllerVariant.PRINTED:
        parts = [0.0, g["g_theta"], 0.0, g["g_v"], 0.0, g_w0]
    else:
        parts = [0.0, g["g_s"], 0.0, g_w0]
    return ca.vertcat(*[ca.repmat(v, n, 1) for v in parts])


@lru_cache(maxsize=None)
def _initial_adaptive_function(structure: ControllerStructure) -> ca.Function:
    c = ca.SX.sym("c", structure.n_c)
    return ca.Function("initial_adaptive", [c], [initial_adaptive(structure, c)], ["c"], ["a0"])


def law(structure: ControllerStructure, t, y, a, ref, c):
    """Torques, adaptive-state derivative and named diagnostics.

    ``y`` is the measured state [x, y, phi, theta, v, omega, theta_dot], ``a`` the adaptive
    state, ``ref`` the reference (REF_NAMES), ``c`` the parameter vector (SX, MX entries or
    numbers).  Returns (tau[2], a_dot[n_adaptive], diag: dict name -> scalar)."""
    c = _check_c(structure, c)
    if structure.variant is ControllerVariant.LQR:
        return _lqr_law(t, y, ref, c)
    k = _SymGains(c)
    n = structure.fuzzy.n_rules
    X, Y, phi, th, v, w, thd = (y[i] for i in range(7))
    x_d, y_d, phi_d, v_d, w_d, v_d_dot, w_d_dot = (ref[i] for i in range(7))
    blocks = {name: a[i * n:(i + 1) * n] for i, name in enumerate(structure.blocks)}

    # planner, (19) and (21)
    x_e, y_e, phi_e = posture_error(X, Y, phi, x_d, y_d, phi_d)
    pg = k.planner_gains()
    v_c, w_c = planner(x_e, y_e, phi_e, v_d, w_d, pg)
    e_v = v - v_c
    e_w = w - w_c
    xi = structure.fuzzy.basis(ca.vertcat(th, thd))   # (31); eta = xi (same membership functions)
    eta = xi
    diag = {"x_e": x_e, "y_e": y_e, "phi_e": phi_e, "v_c": v_c, "omega_c": w_c,
            "e_v": e_v, "e_omega": e_w}

    if structure.variant is ControllerVariant.PRINTED:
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


def _lqr_law(t, y, ref, c):
    """The lqr variant: c = [nominal, LqrGains, K (row-major), N (row-major)]."""
    off = len(PARAM_NAMES)
    g = {name: c[off + i] for i, name in enumerate(LQR_GAIN_NAMES)}
    off += len(LQR_GAIN_NAMES)
    K = ca.reshape(c[off:off + 8], 4, 2).T
    N = ca.reshape(c[off + 8:off + 14], 2, 3).T
    tau, diag = lqr.law(t, y, ref, g, K, N)
    return tau, ca.DM.zeros(0, 1), diag


def _torque_limit(value) -> float:
    return validation.positive_or_inf("controller.torque_limit", value,
                                      "must be a number > 0 (N*m per wheel; math.inf for no limit)")


@dataclass(frozen=True)
class Controller:
    """A controller variant bound to its gains, nominal parameters (what it believes),
    believed actuation, torque limit and fuzzy system."""

    variant: ControllerVariant
    gains: Gains
    nominal: Params
    fuzzy: FuzzySystem
    actuation: Actuation = Actuation.WHEEL
    """The actuation the controller believes (its nominal model)."""
    torque_limit: float = math.inf
    """Saturation of each wheel torque, N*m (math.inf: none); applied after the law."""

    def __post_init__(self):
        object.__setattr__(self, "variant", ControllerVariant.parse(self.variant, "controller.variant"))
        object.__setattr__(self, "actuation", Actuation.parse(self.actuation, "controller.actuation"))
        object.__setattr__(self, "torque_limit", _torque_limit(self.torque_limit))
        want = gains_class(self.variant)
        if not isinstance(self.gains, want):
            raise ValueError(f"controller.gains = {self.gains!r}: the {self.variant.value} "
                             f"variant expects a {want.__name__}")
        if not isinstance(self.nominal, Params):
            raise ValueError(f"controller.nominal = {self.nominal!r}: expected a Params")

    @classmethod
    def build(cls, variant, nominal: Params, gains: Gains | None = None,
              fuzzy: FuzzySystem | None = None, actuation=Actuation.WHEEL,
              torque_limit: float = math.inf) -> "Controller":
        variant = ControllerVariant.parse(variant, "controller.variant")
        return cls(variant, gains or default_gains(variant), nominal,
                   fuzzy or FuzzySystem.section6(2), actuation, torque_limit)

    # ------------------------------------------------------------------ structure and c
    @property
    def structure(self) -> ControllerStructure:
        return ControllerStructure(self.variant, self.actuation, self.fuzzy)

    def param_vector(self) -> np.ndarray:
        """c = [nominal Params (PARAM_NAMES order), gains (their field order)], and for lqr
        the design matrices K, N computed here from the nominal model (``wipcas.control.lqr.design``)."""
        parts = [self.nominal.as_vector(), self.gains.as_vector()]
        if self.variant is ControllerVariant.LQR:
            K, N = lqr.design(self.nominal.as_vector(), self.actuation, self.gains)
            parts += [K.ravel(), N.ravel()]
        return np.concatenate(parts)

    def param_names(self) -> list[str]:
        return self.structure.param_names()

    # ------------------------------------------------------------------ sizes
    @property
    def blocks(self) -> tuple[str, ...]:
        return self.structure.blocks

    @property
    def n_adaptive(self) -> int:
        return self.structure.n_adaptive

    def adaptive_names(self) -> list[str]:
        return [f"{b}[{i}]" for b in self.blocks for i in range(self.fuzzy.n_rules)]

    # ------------------------------------------------------------------ numeric conveniences
    def nominal_gains_upright(self) -> dict[str, float]:
        """Nominal g of (16)-(18) at the upright rest state (from the derived model)."""
        g = nominal_gains(self.structure, self.param_vector())
        return {k: float(v) for k, v in g.items()}

    def initial_adaptive(self) -> np.ndarray:
        """Theta-hat(0) (see :func:`initial_adaptive`), numeric."""
        return np.asarray(_initial_adaptive_function(self.structure)(self.param_vector())).ravel()

    def law(self, t, x, a, ref):
        """:func:`law` with this controller's numeric c.

        Returns (tau[2], a_dot[n_adaptive], diag: dict name -> scalar)."""
        return law(self.structure, t, x, a, ref, ca.DM(self.param_vector()))
