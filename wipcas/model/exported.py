"""Access to the exported model: the CasADi functions written by `make derive`.

Nothing numeric is retyped here: every function is loaded from
``generated/<name>.casadi``, which derive/ produced from the Lagrangian.  generated/
is installed as the package ``wipcas_generated`` (setup.py maps it; an editable
install points at the repository's directory, a wheel carries a copy), and the files
are found with importlib.resources, so an installed wipcas works from any directory.

    plant(variant, actuation)       wip_plant(x[7], u[2], p[10]) -> xdot[7]
    matrices(variant, actuation)    wip_matrices(x, p) -> (M, Vm, G, B)
    subsystems(variant, actuation)  wip_subsystems(x, p) -> (f_omega, g_omega, f_v, g_v, f_theta, g_theta)
    energy()             wip_energy(x, p) -> (T, U)
    wheel_rates()        wip_wheel_rates(x, p) -> [theta_l', theta_r']
    encoders(actuation)  wip_encoders[_body](x, p) -> encoder_rates[2] (what each encoder measures)
    imu()                wip_imu(x, xdot[7], p, h) -> (gyro[3], accel[3]) in the body frame

``actuation`` is ``wheel`` (the paper's input matrix B-bar: the torques act on the wheels
and their reaction acts on nothing that is modelled) or ``body`` (the stator is mounted on
the chassis, so the reaction -(tau_l + tau_r) pitches the body:
``generated/wip_*_body.casadi``, derived model only).  README, "Actuation".

Orders: x = [x, y, phi, theta, v, omega, theta_dot], u = [tau_l, tau_r],
p = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g] (see ``wipcas.model.params``).
"""
from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from wipcas.base.options import Option

#: the installed package that holds generated/ (see setup.py)
GENERATED_PACKAGE = "wipcas_generated"


def _generated_dir() -> Path | None:
    try:
        return Path(str(resources.files(GENERATED_PACKAGE)))
    except (ModuleNotFoundError, NotADirectoryError):   # not installed (or a stale editable install)
        return None


#: where the generated model is (None if wipcas_generated is not installed)
GENERATED_DIR = _generated_dir()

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


def _shape(value) -> tuple[int, int] | None:
    """(rows, cols) of an argument as CasADi will see it; None if it has no shape."""
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        return value.shape
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return (1, 1)
    if value is None or isinstance(value, (bool, str, bytes)):
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if arr.ndim == 0:
        return (1, 1)
    if arr.ndim == 1:
        return (arr.shape[0], 1)
    return arr.shape  # type: ignore[return-value]


class CheckedFunction(ca.Function):
    """A CasADi Function whose call checks the argument shapes first, so that a wrong
    argument gives a ValueError naming it and the expected shape (not CasADi's message
    or a silent scalar broadcast).  Accepted: the declared shape, its transpose, or
    k evaluations side by side (n x k*m)."""

    def __init__(self, f: ca.Function):
        super().__init__(f)

    def _check(self, i: int, value) -> None:
        name = self.name_in(i)
        n, m = self.size_in(i)
        shape = _shape(value)
        if shape is None:
            raise TypeError(f"{self.name()}: argument {name} = {value!r}: expected a numeric "
                            f"array or CasADi expression of shape ({n}, {m})")
        ok = len(shape) == 2 and (shape == (n, m) or shape == (m, n)
                                  or (shape[0] == n and m > 0 and shape[1] % m == 0 and shape[1] > 0))
        if not ok:
            hint = f" {list(STATE_NAMES)}" if name == "x" and n == len(STATE_NAMES) else ""
            raise ValueError(f"{self.name()}: argument {name} has shape {tuple(shape)}; "
                             f"expected ({n}, {m}) = {n * m} values{hint}")

    def __call__(self, *args, **kwargs):
        names = self.name_in()
        if len(args) > len(names):
            raise TypeError(f"{self.name()}: takes {len(names)} arguments {names}, got {len(args)}")
        for i, a in enumerate(args):
            self._check(i, a)
        for k, a in kwargs.items():
            if k not in names:
                raise TypeError(f"{self.name()}: unknown argument {k!r}; arguments are {names}")
            self._check(names.index(k), a)
        return super().__call__(*args, **kwargs)


@lru_cache(maxsize=None)
def load(name: str) -> ca.Function:
    """Load ``generated/<name>.casadi`` (package data of ``wipcas_generated``;
    argument shapes are checked on every call)."""
    if GENERATED_DIR is None:
        raise FileNotFoundError(f"the package {GENERATED_PACKAGE} (the generated model) is not "
                                "installed: reinstall wipcas (`make setup`, or pip install .)")
    path = GENERATED_DIR / f"{name}.casadi"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `make derive` to generate the model")
    return CheckedFunction(ca.Function.load(str(path)))


def function_name(base: str, variant="derived", actuation="wheel") -> str:
    """Name of the generated function ``base`` for a plant variant and actuation."""
    variant = PlantVariant.parse(variant, "vehicle.model")
    actuation = Actuation.parse(actuation, "vehicle.actuation")
    if actuation is Actuation.WHEEL:
        return base + ("" if variant is PlantVariant.DERIVED else "_printed")
    if variant is PlantVariant.PRINTED:
        raise ValueError("vehicle.actuation = 'body' with vehicle.model = 'printed': the body-mounted "
                         "actuation exists only for the derived model; use model = 'derived'")
    return base + "_body"


def plant(variant="derived", actuation="wheel") -> ca.Function:
    """wip_plant(x[7], u[2], p[10]) -> xdot[7] for ``variant`` in {"derived", "printed"}."""
    return load(function_name("wip_plant", variant, actuation))


def matrices(variant="derived", actuation="wheel") -> ca.Function:
    """``wip_matrices[_printed|_body]``: (x[7], p[10]) -> (M[3x3], Vm[3x3], G[3], B[3x2])
    of (14)-(15), for the derived or printed model and the wheel or body actuation."""
    return load(function_name("wip_matrices", variant, actuation))


def subsystems(variant="derived", actuation="wheel") -> ca.Function:
    """``wip_subsystems[_printed|_body]``: (x[7], p[10]) -> (f_omega, g_omega, f_v, g_v,
    f_theta, g_theta) of (16)-(18)."""
    return load(function_name("wip_subsystems", variant, actuation))


def energy() -> ca.Function:
    """``wip_energy``: (x[7], p[10]) -> (T, U), kinetic and potential energy, J."""
    return load("wip_energy")


def wheel_rates() -> ca.Function:
    """``wip_wheel_rates``: (x[7], p[10]) -> [theta_l', theta_r'], the wheel rates, rad/s."""
    return load("wip_wheel_rates")


def encoders(actuation="wheel") -> ca.Function:
    """wip_encoders(x, p) -> encoder_rates [left, right] (rad/s): the wheel's spin for
    ``wheel`` actuation, the spin relative to the body theta_i' - theta' for ``body``
    (``generated/wip_encoders_body.casadi``).  docs/sensors.md."""
    actuation = Actuation.parse(actuation, "vehicle.actuation")
    return load("wip_encoders" + ("" if actuation is Actuation.WHEEL else "_body"))


def imu() -> ca.Function:
    """wip_imu(x, xdot, p, h) -> (gyro, accel): the body's angular velocity (rad/s) and the
    specific force (m/s^2, (0, 0, +g) at rest upright) of an IMU on the pendulum axis at
    height h above the axle, both in the body frame.  Independent of the actuation: it
    reads the accelerations xdot[4:7] (from ``plant(...)``).  docs/sensors.md."""
    return load("wip_imu")
