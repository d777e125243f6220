"""LQR baseline (not in the paper): the planner (21) as the outer loop, an LQR on the
linearised derived model as the inner loop for v, theta and omega.

Design (numeric, in Python, from the nominal parameters and the believed actuation):

* Linearisation of the generated ``wip_plant`` (or ``wip_plant_body``) about upright
  rest, x = 0, u = 0, by CasADi Jacobians (nothing retyped).  Straight upright motion
  at any speed is an equilibrium with the same linearisation.  The inner-loop state is
  z = [v, theta, theta_dot, omega], the input u = [tau_l, tau_r]:
  z' = A z + B u.
* K = lqr(A, B, Q, R) (python-control), Q = diag(q_v, q_theta, q_theta_dot, q_omega),
  R = r I.
* Reference feed-forward N: the steady state (theta_ref, u_ref) in which the linear
  model accelerates at (v_c', omega_c') with theta' = 0, i.e. the solution of
  A z_ref + B u_ref = [v_c', 0, 0, omega_c'].  (v_c', omega_c' from (21) along (20).)

The law (SX, in the closed-loop graph)::

    e   = [v - v_c, theta - theta_ref, theta_dot, omega - omega_c]
    tau = u_ref - K e,   [theta_ref, u_ref] = N [v_c', omega_c']

K (2x4) and N (3x2) are runtime parameters of the graph (the tail of
``Controller.param_vector()``), never constants in it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from wipcas.model import exported as model
from wipcas.base import validation
from wipcas.control.planner import (PlannerGains, PlannerGainsExpr, planner, planner_rates,
                                    posture_error)

#: inner-loop state z, as indices into x = [x, y, phi, theta, v, omega, theta_dot]
Z_INDEX = (4, 3, 6, 5)
Z_NAMES = ("v", "theta", "theta_dot", "omega")
#: names of the design-matrix entries in c (row-major)
K_NAMES = tuple(f"K[{i},{j}]" for i in range(2) for j in range(4))
N_NAMES = tuple(f"N[{i},{j}]" for i in range(3) for j in range(2))


def check_gain_fields(gains) -> None:
    """Every field of a frozen gains dataclass is a finite number > 0 (stored as float);
    ValueError naming ``controller.<field>`` otherwise.  Used by Gains and LqrGains."""
    for f in fields(gains):
        object.__setattr__(gains, f.name,
                           validation.positive(f"controller.{f.name}", getattr(gains, f.name)))


@dataclass(frozen=True)
class LqrGains:
    """Weights of the LQR inner loop and gains of the planner (21).  All > 0."""

    q_v: float
    """Weight on (v - v_c)^2, 1/(m/s)^2."""
    q_theta: float
    """Weight on (theta - theta_ref)^2, 1/rad^2."""
    q_theta_dot: float
    """Weight on theta_dot^2, 1/(rad/s)^2."""
    q_omega: float
    """Weight on (omega - omega_c)^2, 1/(rad/s)^2."""
    r: float
    """Weight on tau_l^2 and tau_r^2 each, 1/(N m)^2."""
    lambda1: float
    """Planner gain of (21) on v_d*y_e, 1/m^2 (the paper's sigma1)."""
    lambda2: float
    """Planner gain of (21) on sin(phi_e), 1/s (the paper's sigma2)."""
    lambda3: float
    """Planner gain of (21) on x_e, 1/s (the paper's sigma3)."""

    def __post_init__(self):
        check_gain_fields(self)

    @classmethod
    def defaults(cls, variant=None) -> "LqrGains":
        """Q = diag(1, 10, 1, 1), R = I and the paper's planner gains (sigma = 2, 1, 2).
        (Faster inner loops need the feed-forward less but peak at 3x the torque.)"""
        return cls(q_v=1.0, q_theta=10.0, q_theta_dot=1.0, q_omega=1.0, r=1.0,
                   lambda1=2.0, lambda2=1.0, lambda3=2.0)

    def as_dict(self):
        """The weights and planner gains as {field name: value}, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def as_vector(self) -> np.ndarray:
        """The values in LQR_GAIN_NAMES order (their part of the parameter vector c)."""
        return np.array([getattr(self, k) for k in LQR_GAIN_NAMES], dtype=float)

    def planner_gains(self) -> PlannerGains:
        """The planner gains (lambda1, lambda2, lambda3) of (21)."""
        return PlannerGains(self.lambda1, self.lambda2, self.lambda3)


LQR_GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in fields(LqrGains))


def linearisation(nominal_vector, actuation) -> tuple[np.ndarray, np.ndarray]:
    """(A 4x4, B 4x2) of z' = A z + B u about upright rest, from the Jacobians of the
    generated plant of the believed actuation with the nominal parameters."""
    f = model.plant("derived", actuation)
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 2)
    xdot = f(x, u, ca.DM(np.asarray(nominal_vector, dtype=float)))
    jac = ca.Function("wip_plant_jacobians", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    Ja, Jb = (np.array(m) for m in jac(np.zeros(7), np.zeros(2)))
    idx = list(Z_INDEX)
    return Ja[np.ix_(idx, idx)], Jb[idx, :]


def design(nominal_vector, actuation, gains: LqrGains) -> tuple[np.ndarray, np.ndarray]:
    """(K 2x4, N 3x2): the LQR gain and the reference feed-forward (module docstring)."""
    K, N = _design(tuple(float(v) for v in np.asarray(nominal_vector).ravel()),
                   model.Actuation.parse(actuation, "controller.actuation"), gains)
    return K.copy(), N.copy()


@lru_cache(maxsize=64)
def _design(nominal: tuple, actuation, gains: LqrGains):
    import control   # python-control; imported here so that wipcas imports without it

    A, B = linearisation(nominal, actuation)
    Q = np.diag([gains.q_v, gains.q_theta, gains.q_theta_dot, gains.q_omega])
    K, _, _ = control.lqr(A, B, Q, gains.r * np.eye(2))
    # rows v', theta_dot', omega' of A z_ref + B u_ref with z_ref = [., theta_ref, 0, .]
    rows = [0, 2, 3]
    M = np.column_stack([A[rows, 1], B[rows, :]])
    N = np.linalg.solve(M, np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]))
    return np.asarray(K, dtype=float), N


def law(t, y, ref, g, K, N):
    """Torques and diagnostics.  ``g``: gains by name (entries of c), ``K`` (2x4) and
    ``N`` (3x2) SX/DM matrices read from c."""
    X, Y, phi, th, v, w, thd = (y[i] for i in range(7))
    x_d, y_d, phi_d, v_d, w_d, v_d_dot, w_d_dot = (ref[i] for i in range(7))
    pg = PlannerGainsExpr(g["lambda1"], g["lambda2"], g["lambda3"])
    x_e, y_e, phi_e = posture_error(X, Y, phi, x_d, y_d, phi_d)          # (19)
    v_c, w_c = planner(x_e, y_e, phi_e, v_d, w_d, pg)                     # (21)
    v_c_dot, w_c_dot = planner_rates(x_e, y_e, phi_e, v, w, v_d, w_d, v_d_dot, w_d_dot, pg)
    ff = ca.mtimes(N, ca.vertcat(v_c_dot, w_c_dot))
    e = ca.vertcat(v - v_c, th - ff[0], thd, w - w_c)
    tau = ff[1:] - ca.mtimes(K, e)
    diag = {"x_e": x_e, "y_e": y_e, "phi_e": phi_e, "v_c": v_c, "omega_c": w_c,
            "e_v": v - v_c, "e_omega": w - w_c, "v_c_dot": v_c_dot, "omega_c_dot": w_c_dot,
            "theta_ref": ff[0], "tau_v": tau[0] + tau[1], "tau_omega": tau[1] - tau[0]}
    return tau, diag
