"""Discrete-time controller and plant for the firmware (issue 4), and their C.

Everything here is *composed* from the expressions the Python continuous-time
loop uses (``wipcas.closedloop``): the controller is ``Controller.law`` of
``Scenario.paper('corrected')``, the plant is ``wip_plant`` of the derived
model (``generated/wip_plant.casadi``), the reference is
``Trajectory.function()``.  Nothing is retyped.

CasADi functions (orders as in ``derive/export.py``):

``wip_controller_step(y[7], ref[7], a[n_a], dt) -> (tau[2], a_next[n_a])``
    planner (19), (21) + corrected controller + one explicit-Euler step of the
    adaptive parameters, ``a_next = a + dt * a_dot``.  The *nominal* vehicle
    parameters (``Params.paper()``) and the gains (``Gains.corrected()``) are
    baked in as constants: ``Controller.law`` substitutes the numeric
    parameter vector c into the parameterised ``wipcas.controllers.law``
    (which would also accept c as an input).
``wip_controller_init() -> a0[n_a]``
    ``Controller.initial_adaptive()`` (f-hat = 0, g-hat = nominal g at rest),
    as constants.
``wip_plant_step(x[7], u[2], p[10], dt) -> x_next[7]``
    one classical RK4 step of ``wip_plant`` with ``u`` held constant (ZOH).
``wip_reference(t) -> ref[7]``
    the paper reference (circle R = 2 m, omega = 0.5 rad/s).

:func:`write` puts them into ``<out>/c/`` in double (``<name>.c/.h``) and genuine
single precision (``<name>_f32.c/.h``, C functions ``<name>_f32``, via
``derive.c_precision``); ``make derive`` calls it.  :func:`simulate_discrete`
is the Python discrete closed loop running the same CasADi step functions,
the reference for the C loop (``embedded/host/wip_sim.c``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from .controllers import Controller, ControllerVariant
from .params import PARAM_NAMES, Params
from .trajectory import REF_NAMES

__all__ = [
    "STEP_NAMES", "DT", "FALL_LIMIT", "paper_scenario", "controller_step_function",
    "controller_init_function", "plant_step_function", "reference_function",
    "functions", "write", "simulate_discrete", "DiscreteResult",
]

#: sample time of the firmware, s
DT = 1e-3
#: |theta| at which the vehicle has fallen (same as wipcas.closedloop.FALL_ANGLE)
FALL_LIMIT = math.pi / 2

STEP_NAMES = ("wip_controller_step", "wip_plant_step", "wip_reference")

_Y_DOC = ("y[7] = measured state [x, y, phi, theta, v, omega, theta_dot]  "
          "(m, m, rad, rad, m/s, rad/s, rad/s)")
_X_DOC = "x[7] = [x, y, phi, theta, v, omega, theta_dot]  (m, m, rad, rad, m/s, rad/s, rad/s)"
_REF_DOC = ("ref[7] = [x_d, y_d, phi_d, v_d, omega_d, v_d_dot, omega_d_dot]  "
            "(m, m, rad, m/s, rad/s, m/s^2, rad/s^2)")
_U_DOC = "u[2] = [tau_l, tau_r]  (N*m, wheel torques, held constant over dt)"
_TAU_DOC = "tau[2] = [tau_l, tau_r]  (N*m, unsaturated wheel torques)"
_P_DOC = ("p[10] = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]  "
          "(kg, kg, kg, kg*m^2, kg*m^2, kg*m^2, m, m, m, m/s^2)")
_DT_DOC = "dt  (s, sample time; the firmware uses 1e-3)"


def paper_scenario():
    """The scenario the firmware is generated for: ``Scenario.paper('corrected')``."""
    from .scenario import Scenario
    return Scenario.paper("corrected")


def _controller(scenario=None) -> Controller:
    ctrl = (scenario or paper_scenario()).controller
    if ctrl.variant is not ControllerVariant.CORRECTED:
        raise ValueError("only the corrected controller is generated for the firmware")
    return ctrl


def _adaptive_doc(ctrl: Controller) -> str:
    n = ctrl.fuzzy.n_rules
    parts = ", ".join(f"{b}[{n}]" for b in ctrl.blocks)
    return f"a[{ctrl.n_adaptive}] = [{parts}]  (adaptive fuzzy parameters, rule order of wipcas.fuzzy)"


# --------------------------------------------------------------------------- functions
def controller_step_function(scenario=None, name: str = "wip_controller_step") -> ca.Function:
    ctrl = _controller(scenario)
    y = ca.SX.sym("y", 7)
    ref = ca.SX.sym("ref", 7)
    a = ca.SX.sym("a", ctrl.n_adaptive)
    dt = ca.SX.sym("dt")
    t = ca.SX.sym("t")
    tau, a_dot, _ = ctrl.law(t, y, a, ref)
    if ca.depends_on(ca.vertcat(tau, a_dot), t):
        raise RuntimeError("Controller.law depends on t: the step function needs a time input")
    return ca.Function(name, [y, ref, a, dt], [tau, a + dt * a_dot],
                       ["y", "ref", "a", "dt"], ["tau", "a_next"])


def controller_init_function(scenario=None, name: str = "wip_controller_init") -> ca.Function:
    a0 = ca.DM(_controller(scenario).initial_adaptive())
    return ca.Function(name, [], [ca.SX(a0)], [], ["a0"])


def _load_plant(out: Path | None) -> ca.Function:
    """wip_plant of the derived model: the file just written by `make derive` if any."""
    if out is not None and (Path(out) / "wip_plant.casadi").is_file():
        return ca.Function.load(str(Path(out) / "wip_plant.casadi"))
    from . import model
    return model.plant("derived")


def plant_step_function(name: str = "wip_plant_step", plant: ca.Function | None = None) -> ca.Function:
    f = plant or _load_plant(None)
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    dt = ca.SX.sym("dt")
    k1 = f(x, u, p)
    k2 = f(x + dt / 2 * k1, u, p)
    k3 = f(x + dt / 2 * k2, u, p)
    k4 = f(x + dt * k3, u, p)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [x, u, p, dt], [x_next], ["x", "u", "p", "dt"], ["x_next"])


def reference_function(scenario=None, name: str = "wip_reference") -> ca.Function:
    f = (scenario or paper_scenario()).trajectory.function()
    t = ca.SX.sym("t")
    return ca.Function(name, [t], [f(t)], ["t"], ["ref"])


@dataclass(frozen=True)
class _File:
    stem: str
    functions: tuple            # builders: suffix -> list of ca.Function
    summary: str
    args: tuple[str, ...]
    results: tuple[str, ...]


def functions(out: Path | None = None, scenario=None, suffix: str = ""):
    """{file stem: [ca.Function, ...]}; C names get ``suffix`` (e.g. '_f32')."""
    sc = scenario or paper_scenario()
    plant = _load_plant(out)
    return {
        "wip_controller_step": [controller_step_function(sc, "wip_controller_step" + suffix),
                                controller_init_function(sc, "wip_controller_init" + suffix)],
        "wip_plant_step": [plant_step_function("wip_plant_step" + suffix, plant)],
        "wip_reference": [reference_function(sc, "wip_reference" + suffix)],
    }


def _header(stem: str, precision: str, sc) -> list[str]:
    from derive import export
    import sympy as sp
    ctrl = _controller(sc)
    suf = "_f32" if precision == "single" else ""
    real = "float (genuine single precision: float literals, sinf/cosf/expf)" if suf else "double"
    common = [f"Generated by `{export.COMMAND}` via wipcas/codegen.py.  Do not edit.",
              f"SymPy {sp.__version__}, CasADi {ca.__version__}.  casadi_real = {real}, casadi_int = int.",
              "Work arrays: <name>_SZ_ARG/_SZ_RES/_SZ_IW/_SZ_W in the header; mem argument unused."]
    if stem == "wip_controller_step":
        n = ctrl.fuzzy.n_rules
        return [
            f"wip_controller_step{suf}: one sample of the corrected adaptive fuzzy / sliding-mode",
            "controller of Yue et al. (2015) (wipcas.controllers.Controller.law): planner (19), (21),",
            f"{len(ctrl.blocks)} fuzzy blocks x {n} rules, and one explicit-Euler step a_next = a + dt*a_dot.",
            "Nominal parameters Params.paper() and gains Gains.corrected() are baked-in constants:",
            "  nominal p = [" + ", ".join(f"{k}={v:g}" for k, v in ctrl.nominal.as_dict().items()) + "]",
            "  gains: " + ", ".join(f"{k}={v:g}" for k, v in ctrl.gains.as_dict().items()),
            *common,
            f"wip_controller_step{suf}(y, ref, a, dt) -> (tau, a_next):",
            f"  {_Y_DOC}", f"  {_REF_DOC}", f"  {_adaptive_doc(ctrl)}", f"  {_DT_DOC}",
            f"  -> {_TAU_DOC}", f"  -> a_next[{ctrl.n_adaptive}], same order as a",
            f"wip_controller_init{suf}() -> a0[{ctrl.n_adaptive}]: Controller.initial_adaptive(),",
            "  f-hat = 0, g-hat = nominal g at the upright rest state (every rule).",
        ]
    if stem == "wip_plant_step":
        return [
            f"wip_plant_step{suf}: one classical RK4 step of wip_plant (derived model, eqs (12), (13),",
            "(16)-(18)) with the torque held constant over the step (zero-order hold).",
            *common,
            f"wip_plant_step{suf}(x, u, p, dt) -> x_next:",
            f"  {_X_DOC}", f"  {_U_DOC}", f"  {_P_DOC}", "  dt  (s, step)",
            "  -> x_next[7], same order as x",
        ]
    tr = sc.trajectory
    keys = ", ".join(f"{k}={v:g}" for k, v in tr.keys.items())
    return [
        f"wip_reference{suf}: reference trajectory '{tr.kind.value}' ({keys}) of the paper scenario",
        "(wipcas.trajectory.Trajectory.function()).",
        *common,
        f"wip_reference{suf}(t) -> ref:", "  t  (s)", f"  -> {_REF_DOC}",
    ]


def write(out: Path, scenario=None) -> list[Path]:
    """Write the double and single-precision C into ``<out>/c``; returns the paths."""
    from derive import c_precision, export
    out = Path(out)
    cdir = out / "c"
    sc = scenario or paper_scenario()
    written = []
    for precision, suffix in (("double", ""), ("single", "_f32")):
        for stem, fns in functions(out, sc, suffix).items():
            name = stem + suffix
            c_path, h_path = c_precision.generate_c(fns, name, cdir, precision=precision)
            head = export._c_comment(_header(stem, precision, sc))
            for p in (c_path, h_path):
                p.write_text(head + p.read_text())
                written.append(p)
    dims = cdir / "wip_controller_dims.h"
    dims.write_text(_dims_header(sc))
    written.append(dims)
    return written


def _dims_header(sc) -> str:
    """Sizes and defaults shared by the double and float builds (no casadi_real in it)."""
    from derive import export
    import sympy as sp
    ctrl = _controller(sc)
    lines = [
        "wip_controller_dims.h: sizes of wip_controller_step / wip_plant_step / wip_reference",
        "(double and _f32) and the scenario defaults, for the firmware wrapper.",
        f"Generated by `{export.COMMAND}` via wipcas/codegen.py.  Do not edit.",
        f"SymPy {sp.__version__}, CasADi {ca.__version__}.",
    ]
    defs = [
        ("WIP_N_STATE", "7", "y, x: [x, y, phi, theta, v, omega, theta_dot]"),
        ("WIP_N_REF", str(len(REF_NAMES)), "ref: [" + ", ".join(REF_NAMES) + "]"),
        ("WIP_N_TAU", "2", "tau: [tau_l, tau_r], N*m"),
        ("WIP_N_PARAM", str(len(PARAM_NAMES)), "p: [" + ", ".join(PARAM_NAMES) + "]"),
        ("WIP_N_RULES", str(ctrl.fuzzy.n_rules), "fuzzy rules per block"),
        ("WIP_N_ADAPTIVE", str(ctrl.n_adaptive), "a: [" + ", ".join(ctrl.blocks) + "]"),
        ("WIP_DT_DEFAULT", repr(DT), "sample time, s"),
        ("WIP_FALL_LIMIT_DEFAULT", repr(FALL_LIMIT), "|theta| limit, rad (pi/2, as wipcas.closedloop)"),
    ]
    body = "".join(f"#define {n} {v}  /* {d} */\n" for n, v, d in defs)
    return (export._c_comment(lines) + "#ifndef WIP_CONTROLLER_DIMS_H\n#define WIP_CONTROLLER_DIMS_H\n"
            + body + "#endif\n")


# --------------------------------------------------------------------------- discrete loop
@dataclass
class DiscreteResult:
    t: np.ndarray          # (n+1,)  sample times k*dt
    x: np.ndarray          # (n+1, 7) plant state at t[k]
    tau: np.ndarray        # (n, 2)  torque applied over [t[k], t[k+1])
    a: np.ndarray          # (n+1, n_a) adaptive state at t[k]
    ref: np.ndarray        # (n, 7)  reference at t[k]


@lru_cache(maxsize=4)
def _step_functions(scenario):
    return (controller_step_function(scenario), plant_step_function(),
            reference_function(scenario))


def simulate_discrete(scenario=None, t_end: float = 20.0, dt: float = DT,
                      tau_max: float = math.inf, x0=None) -> DiscreteResult:
    """Sampled-data closed loop with the CasADi step functions the C is generated from.

    At t_k = k*dt: ref = wip_reference(t_k); (tau, a) = wip_controller_step(x, ref, a, dt);
    tau is clipped to [-tau_max, tau_max]; x = wip_plant_step(x, tau, p_true, dt).
    Initial state: ``ClosedLoop(scenario).initial_state()`` (or ``x0`` = [x (7), a (n_a)]).
    """
    from .closedloop import ClosedLoop
    from .model import PlantVariant
    sc = scenario or paper_scenario()
    if isinstance(sc, Params):
        from .scenario import Scenario
        sc = Scenario.paper("corrected", vehicle=sc)
    if sc.vehicle_model is not PlantVariant.DERIVED:
        raise ValueError("wip_plant_step is generated from the derived plant only")
    ctrl = _controller(sc)
    F_c, F_p, F_r = _step_functions(sc)
    X0 = np.asarray(ClosedLoop(sc).initial_state() if x0 is None else x0, dtype=float)
    n_a = ctrl.n_adaptive
    n = int(round(t_end / dt))
    p = sc.vehicle.as_vector()
    xs = np.empty((n + 1, 7))
    as_ = np.empty((n + 1, n_a))
    taus = np.empty((n, 2))
    refs = np.empty((n, 7))
    x, a = X0[:7].copy(), X0[7:].copy()
    xs[0], as_[0] = x, a
    for k in range(n):
        r = np.asarray(F_r(k * dt)).ravel()
        tau, a_next = F_c(x, r, a, dt)
        tau = np.clip(np.asarray(tau).ravel(), -tau_max, tau_max)
        a = np.asarray(a_next).ravel()
        x = np.asarray(F_p(x, tau, p, dt)).ravel()
        xs[k + 1], as_[k + 1], taus[k], refs[k] = x, a, tau, r
    return DiscreteResult(np.arange(n + 1) * dt, xs, taus, as_, refs)
