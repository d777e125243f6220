"""Access to the exported model: the CasADi functions written by `make derive`.

Nothing numeric is retyped here: every function is loaded from
``generated/<name>.casadi``, which derive/ produced from the Lagrangian.

    plant(variant, actuation)       wip_plant(x[7], u[2], p[10]) -> xdot[7]
    matrices(variant, actuation)    wip_matrices(x, p) -> (M, Vm, G, B)
    subsystems(variant, actuation)  wip_subsystems(x, p) -> (f_omega, g_omega, f_v, g_v, f_theta, g_theta)
    energy()             wip_energy(x, p) -> (T, U)
    wheel_rates()        wip_wheel_rates(x, p) -> [theta_l', theta_r']

``actuation`` is ``wheel`` (the paper's input matrix B-bar: the motor reaction acts on
the ground through the wheel only) or ``body`` (the stator is mounted on the chassis, so
the reaction torque acts on the body: ``generated/wip_*_body.casadi``, derived model only).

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


class Actuation(Option):
    """Where the motor reaction torque acts: ``wheel`` (the paper's B-bar, the default) or
    ``body`` (stator on the chassis: -tau acts on the body tilt)."""

    WHEEL = "wheel"
    BODY = "body"


@lru_cache(maxsize=None)
def load(name: str) -> ca.Function:
    """Load ``generated/<name>.casadi``."""
    path = GENERATED_DIR / f"{name}.casadi"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `make derive` to generate the model")
    return ca.Function.load(str(path))


def function_name(base: str, variant="derived", actuation="wheel") -> str:
    """Name of the generated function ``base`` for a plant variant and actuation."""
    variant = PlantVariant.parse(variant, "vehicle.model")
    actuation = Actuation.parse(actuation, "vehicle.actuation")
    if actuation is Actuation.WHEEL:
        return base + ("" if variant is PlantVariant.DERIVED else "_printed")
    if variant is PlantVariant.PRINTED:
        raise ValueError("vehicle.actuation = 'body' with vehicle.model = 'printed': the body-mounted "
                         "actuation exists only for the derived model; use model = 'derived'")
    name = base + "_body"
    if not (GENERATED_DIR / f"{name}.casadi").is_file():
        raise ValueError(f"vehicle.actuation = 'body': generated/{name}.casadi is not available "
                         "(the body-mounted model has not been derived in this checkout); "
                         "use actuation = 'wheel'")
    return name


def plant(variant="derived", actuation="wheel") -> ca.Function:
    """wip_plant(x[7], u[2], p[10]) -> xdot[7] for ``variant`` in {"derived", "printed"}."""
    return load(function_name("wip_plant", variant, actuation))


def matrices(variant="derived", actuation="wheel") -> ca.Function:
    return load(function_name("wip_matrices", variant, actuation))


def subsystems(variant="derived", actuation="wheel") -> ca.Function:
    return load(function_name("wip_subsystems", variant, actuation))


def energy() -> ca.Function:
    return load("wip_energy")


def wheel_rates() -> ca.Function:
    return load("wip_wheel_rates")
