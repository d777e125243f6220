"""Closed-loop trajectory planner of Yue et al. (2015), Section 3, eqs (19)-(24).

* :func:`posture_error`  -- posture error q_e in the vehicle frame, eq (19).
* :func:`error_dynamics` -- its time derivative for a unicycle tracking a
  nonholonomic reference, eq (20).
* :func:`planner`        -- the planner / kinematic controller (v_c, omega_c), eq (21).
* :func:`planner_rates`  -- (v_c', omega_c'), the time derivative of (21) along
  (20), obtained with CasADi jacobians (needed by the velocity controllers).
* :func:`lyapunov_V1`    -- the Lyapunov function (22); with ideal velocity
  tracking (v, omega) = (v_c, omega_c) its derivative is (24),
  V1' = -lambda3 x_e^2 - (lambda2/lambda1) sin^2 phi_e <= 0.

Notes on the paper.  The bracket in (23) prints ``+ omega x_e`` inside the
``y_e`` term; differentiating (19) gives ``y_e' = v_d sin(phi_e) - omega x_e``
as in (20), and only with that sign do the ``omega x_e y_e`` terms cancel to
give (24).  (20) is used here.

All functions accept scalar CasADi ``SX``/``MX``/``DM`` expressions or finite
real numbers, and return CasADi expressions of the matching type (``DM`` when
all arguments are numbers).  Every function is a thin wrapper around a cached
SX ``casadi.Function``, so the expressions can be code-generated to C.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from wipcas.base import validation
from wipcas.base.validation import finite_float, is_real as _is_real, show_value

__all__ = [
    "PlannerGains",
    "posture_error",
    "error_dynamics",
    "planner",
    "planner_rates",
    "lyapunov_V1",
]


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class PlannerGains:
    """Positive gains lambda1, lambda2, lambda3 of the planner (21)."""

    lambda1: float
    """Gain on v_d * y_e in omega_c; also weights the heading term of V1 (22)."""
    lambda2: float
    """Gain on sin(phi_e) in omega_c."""
    lambda3: float
    """Gain on x_e in v_c."""

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, validation.positive(
                f"PlannerGains.{f.name}", getattr(self, f.name),
                "allowed: a finite real number > 0 (bool is not accepted)"))

    @classmethod
    def paper(cls) -> "PlannerGains":
        """Section 6 values lambda1 = lambda3 = 2, lambda2 = 1.

        The paper's list of design coefficients gives "sigma1 = sigma3 = 2,
        sigma2 = 1" and names no lambda values; as no sigma_i appears anywhere
        else in the paper we read them as the planner gains lambda_i of (21).
        """
        return cls(lambda1=2.0, lambda2=1.0, lambda3=2.0)


# --------------------------------------------------------------------------- helpers
def _scalar(name: str, value: Any) -> Any:
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        if not value.is_scalar():
            raise ValueError(f"{name} has shape {value.shape}; allowed: a scalar (1x1) "
                             "SX/MX/DM or a finite real number")
        return value
    if isinstance(value, np.ndarray) and value.size == 1 and value.dtype.kind in "iuf":
        value = value.reshape(()).item()
    if not _is_real(value) or finite_float(value) is None:
        raise ValueError(f"{name} = {show_value(value)} (type {type(value).__name__}); allowed: a "
                         "scalar SX/MX/DM or a finite real number (bool is not accepted)")
    return float(value)


class PlannerGainsExpr(NamedTuple):
    """The planner gains as scalar expressions (SX/MX entries, e.g. of the controller's
    parameter vector c) or numbers; validated by the functions that use them."""

    lambda1: Any
    lambda2: Any
    lambda3: Any


def _gains(gains: Any) -> tuple[Any, Any, Any]:
    if isinstance(gains, PlannerGains):
        return gains.lambda1, gains.lambda2, gains.lambda3
    if isinstance(gains, PlannerGainsExpr):
        return tuple(_scalar(f"lambda{i + 1}", g) for i, g in enumerate(gains))
    raise ValueError(f"gains = {gains!r} (type {type(gains).__name__}); allowed: a "
                     "PlannerGains instance (e.g. PlannerGains.paper()) or a PlannerGainsExpr")


def _call(fn: ca.Function, names: tuple[str, ...], values: tuple[Any, ...]) -> tuple[Any, ...]:
    args = [_scalar(n, v) for n, v in zip(names, values)]
    if any(isinstance(a, ca.MX) for a in args) and any(isinstance(a, ca.SX) for a in args):
        raise ValueError(f"arguments {names} mix SX and MX expressions; allowed: all "
                         "symbolic arguments of one type (SX or MX), or numbers")
    out = fn(*args)
    return tuple(out) if isinstance(out, (list, tuple)) else (out,)


def _syms(*names: str) -> list[ca.SX]:
    return [ca.SX.sym(n) for n in names]


# --------------------------------------------------------------------------- symbolic core
def _posture_error_expr(x, y, phi, x_d, y_d, phi_d):
    """Eq (19)."""
    c, s = ca.cos(phi), ca.sin(phi)
    dx, dy = x_d - x, y_d - y
    return c * dx + s * dy, -s * dx + c * dy, phi_d - phi


def _error_dynamics_expr(x_e, y_e, phi_e, v, omega, v_d, omega_d):
    """Eq (20)."""
    return (v_d * ca.cos(phi_e) + omega * y_e - v,
            v_d * ca.sin(phi_e) - omega * x_e,
            omega_d - omega)


def _planner_expr(x_e, y_e, phi_e, v_d, omega_d, l1, l2, l3):
    """Eq (21)."""
    return (v_d * ca.cos(phi_e) + l3 * x_e,
            omega_d + l1 * v_d * y_e + l2 * ca.sin(phi_e))


def _lyapunov_expr(x_e, y_e, phi_e, l1):
    """Eq (22)."""
    return 0.5 * x_e ** 2 + 0.5 * y_e ** 2 + (1.0 - ca.cos(phi_e)) / l1


_POSTURE_IN = ("x", "y", "phi", "x_d", "y_d", "phi_d")
_ERRDYN_IN = ("x_e", "y_e", "phi_e", "v", "omega", "v_d", "omega_d")
_PLANNER_IN = ("x_e", "y_e", "phi_e", "v_d", "omega_d", "lambda1", "lambda2", "lambda3")
_RATES_IN = ("x_e", "y_e", "phi_e", "v", "omega", "v_d", "omega_d", "v_d_dot",
             "omega_d_dot", "lambda1", "lambda2", "lambda3")
_V1_IN = ("x_e", "y_e", "phi_e", "lambda1")


@lru_cache(maxsize=None)
def _posture_error_fn() -> ca.Function:
    a = _syms(*_POSTURE_IN)
    return ca.Function("wip_posture_error", a, list(_posture_error_expr(*a)),
                       list(_POSTURE_IN), ["x_e", "y_e", "phi_e"])


@lru_cache(maxsize=None)
def _error_dynamics_fn() -> ca.Function:
    a = _syms(*_ERRDYN_IN)
    return ca.Function("wip_error_dynamics", a, list(_error_dynamics_expr(*a)),
                       list(_ERRDYN_IN), ["x_e_dot", "y_e_dot", "phi_e_dot"])


@lru_cache(maxsize=None)
def _planner_fn() -> ca.Function:
    a = _syms(*_PLANNER_IN)
    return ca.Function("wip_planner", a, list(_planner_expr(*a)),
                       list(_PLANNER_IN), ["v_c", "omega_c"])


@lru_cache(maxsize=None)
def _planner_rates_fn() -> ca.Function:
    a = _syms(*_RATES_IN)
    x_e, y_e, phi_e, v, omega, v_d, omega_d, v_d_dot, omega_d_dot, l1, l2, l3 = a
    vc = ca.vertcat(*_planner_expr(x_e, y_e, phi_e, v_d, omega_d, l1, l2, l3))
    # Chain rule along (20): d/dt vc = d vc/d z * z', z = (q_e, v_d, omega_d).
    z = ca.vertcat(x_e, y_e, phi_e, v_d, omega_d)
    z_dot = ca.vertcat(*_error_dynamics_expr(x_e, y_e, phi_e, v, omega, v_d, omega_d),
                       v_d_dot, omega_d_dot)
    rates = ca.mtimes(ca.jacobian(vc, z), z_dot)
    return ca.Function("wip_planner_rates", a, [rates[0], rates[1]],
                       list(_RATES_IN), ["v_c_dot", "omega_c_dot"])


@lru_cache(maxsize=None)
def _lyapunov_fn() -> ca.Function:
    a = _syms(*_V1_IN)
    return ca.Function("wip_lyapunov_V1", a, [_lyapunov_expr(*a)], list(_V1_IN), ["V1"])


# --------------------------------------------------------------------------- public API
def posture_error(x: Any, y: Any, phi: Any, x_d: Any, y_d: Any, phi_d: Any) -> tuple[Any, Any, Any]:
    """Posture error (x_e, y_e, phi_e) of eq (19): the reference minus the actual
    posture, rotated into the vehicle frame,

    x_e = cos(phi) (x_d - x) + sin(phi) (y_d - y),
    y_e = -sin(phi) (x_d - x) + cos(phi) (y_d - y),
    phi_e = phi_d - phi.
    """
    return _call(_posture_error_fn(), _POSTURE_IN, (x, y, phi, x_d, y_d, phi_d))


def error_dynamics(x_e: Any, y_e: Any, phi_e: Any, v: Any, omega: Any,
                   v_d: Any, omega_d: Any) -> tuple[Any, Any, Any]:
    """Posture error dynamics (x_e', y_e', phi_e') of eq (20),

    x_e' = v_d cos(phi_e) + omega y_e - v,
    y_e' = v_d sin(phi_e) - omega x_e,
    phi_e' = omega_d - omega,

    for a unicycle (x' = v cos phi, y' = v sin phi, phi' = omega) tracking a
    nonholonomic reference (x_d' = v_d cos phi_d, y_d' = v_d sin phi_d,
    phi_d' = omega_d).  (23) misprints the sign of omega x_e; (20) is correct.
    """
    return _call(_error_dynamics_fn(), _ERRDYN_IN, (x_e, y_e, phi_e, v, omega, v_d, omega_d))


def planner(x_e: Any, y_e: Any, phi_e: Any, v_d: Any, omega_d: Any,
            gains: PlannerGains) -> tuple[Any, Any]:
    """Commanded velocities (v_c, omega_c) of the closed-loop planner, eq (21),

    v_c = v_d cos(phi_e) + lambda3 x_e,
    omega_c = omega_d + lambda1 v_d y_e + lambda2 sin(phi_e).
    """
    return _call(_planner_fn(), _PLANNER_IN, (x_e, y_e, phi_e, v_d, omega_d, *_gains(gains)))


def planner_rates(x_e: Any, y_e: Any, phi_e: Any, v: Any, omega: Any, v_d: Any,
                  omega_d: Any, v_d_dot: Any, omega_d_dot: Any,
                  gains: PlannerGains) -> tuple[Any, Any]:
    """(v_c', omega_c'): time derivatives of the planner output (21) when the
    posture errors evolve by (20) with the actual velocities (v, omega) and the
    reference velocities change at rates (v_d_dot, omega_d_dot).

    Computed as jacobian((21), (x_e, y_e, phi_e, v_d, omega_d)) times
    ((20), v_d_dot, omega_d_dot) with CasADi, not retyped by hand.
    """
    return _call(_planner_rates_fn(), _RATES_IN,
                 (x_e, y_e, phi_e, v, omega, v_d, omega_d, v_d_dot, omega_d_dot,
                  *_gains(gains)))


def lyapunov_V1(x_e: Any, y_e: Any, phi_e: Any, gains: PlannerGains) -> Any:
    """Lyapunov function of eq (22), V1 = x_e^2/2 + y_e^2/2 + (1 - cos phi_e)/lambda1.

    With (v, omega) = (v_c, omega_c) of (21), V1' = -lambda3 x_e^2
    - (lambda2/lambda1) sin^2(phi_e) <= 0, eq (24).
    """
    l1, _, _ = _gains(gains)
    return _call(_lyapunov_fn(), _V1_IN, (x_e, y_e, phi_e, l1))[0]
