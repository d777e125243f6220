"""Access to the exported model: the CasADi functions written by `make derive`.

Nothing numeric is retyped here: every function is loaded from
``generated/<name>.casadi``, which derive/ produced from the Lagrangian.

    plant(variant)       wip_plant(x[7], u[2], p[10]) -> xdot[7]
    matrices(variant)    wip_matrices(x, p) -> (M, Vm, G, B)
    subsystems(variant)  wip_subsystems(x, p) -> (f_omega, g_omega, f_v, g_v, f_theta, g_theta)
    energy()             wip_energy(x, p) -> (T, U)
    wheel_rates()        wip_wheel_rates(x, p) -> [theta_l', theta_r']

Orders: x = [x, y, phi, theta, v, omega, theta_dot], u = [tau_l, tau_r],
p = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g] (see ``wipcas.params``).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import casadi as ca

from .options import Option

GENERATED_DIR = Path(__file__).resolve().parent.parent / "generated"

STATE_NAMES = ("x", "y", "phi", "theta", "v", "omega", "theta_dot")
INPUT_NAMES = ("tau_l", "tau_r")


class PlantVariant(Option):
    """Which model: the derivation (``derived``) or the paper's printed matrices (``printed``)."""

    DERIVED = "derived"
    PRINTED = "printed"


@lru_cache(maxsize=None)
def load(name: str) -> ca.Function:
    """Load ``generated/<name>.casadi``."""
    path = GENERATED_DIR / f"{name}.casadi"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `make derive` to generate the model")
    return ca.Function.load(str(path))


def _suffix(variant) -> str:
    return "" if PlantVariant.parse(variant, "variant") is PlantVariant.DERIVED else "_printed"


def plant(variant="derived") -> ca.Function:
    """wip_plant(x[7], u[2], p[10]) -> xdot[7] for ``variant`` in {"derived", "printed"}."""
    return load("wip_plant" + _suffix(variant))


def matrices(variant="derived") -> ca.Function:
    return load("wip_matrices" + _suffix(variant))


def subsystems(variant="derived") -> ca.Function:
    return load("wip_subsystems" + _suffix(variant))


def energy() -> ca.Function:
    return load("wip_energy")


def wheel_rates() -> ca.Function:
    return load("wip_wheel_rates")
