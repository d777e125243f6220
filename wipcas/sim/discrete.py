"""The sampled-data (discrete-time) controller and plant of the firmware (issue 4).

Everything here is *composed* from the expressions the Python continuous-time
loop uses (``wipcas.sim.closedloop``): the controller is ``Controller.law``, the
plant is ``wip_plant`` of the derived model (``generated/wip_plant.casadi``),
the reference is ``Trajectory.function()``.  Nothing is retyped.

CasADi functions (orders as in the README, "Orders and units"):

``wip_controller_step(y[7], ref[7], a[n_a], dt, c[n_c]) -> (tau[2], a_next[n_a])``
    planner (19), (21) + corrected controller + one explicit-Euler step of the
    adaptive parameters, ``a_next = a + dt * a_dot``.  ``c`` =
    ``Controller.param_vector()`` (nominal parameters, then gains) is an input:
    the function depends only on the controller structure, so one firmware
    image serves any vehicle.
``wip_controller_init(c[n_c]) -> a0[n_a]``
    ``initial_adaptive(structure, c)`` (f-hat = 0, g-hat = nominal g at rest).
``wip_plant_step(x[7], u[2], p[10], dt) -> x_next[7]``
    one classical RK4 step of ``wip_plant`` with ``u`` held constant (ZOH).
``wip_reference(t) -> ref[7]``
    the scenario's reference.

:mod:`wipcas.cgen.firmware` writes them as C.  :func:`simulate_discrete` is the
Python discrete closed loop running the same CasADi step functions, the
reference for the C loop (``embedded/host/wip_sim.c``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from wipcas.base import validation
from wipcas.model.limits import FALL_ANGLE
from wipcas.control import registry
from wipcas.control.controllers import Controller, ControllerStructure, initial_adaptive, law
from wipcas.model.exported import STATE_NAMES, Actuation
from wipcas.model.params import PARAM_NAMES
from wipcas.sim.integration import noise_samples
from wipcas.sim.scenario import FIRMWARE_DT

__all__ = [
    "DT", "FALL_LIMIT", "paper_scenario", "firmware_controller", "controller_step_function",
    "controller_init_function", "plant_step_function", "reference_function",
    "functions", "simulate_discrete", "DiscreteResult",
]

#: sample time of the firmware, s (= sim.scenario.FIRMWARE_DT, its one definition): the
#: generated WIP_DT_DEFAULT, cgen.config.DT_DEFAULT and simulate_discrete's default
DT = FIRMWARE_DT
#: |theta| at which the vehicle has fallen (the continuous loop's)
FALL_LIMIT = FALL_ANGLE


def paper_scenario():
    """The scenario the firmware is generated for: ``Scenario.paper('corrected')``."""
    from wipcas.sim.scenario import Scenario
    return Scenario.paper("corrected")


def firmware_controller(scenario=None) -> Controller:
    """The scenario's controller, if its family declares firmware support
    (``ControllerFamily.firmware``; of the built-in ones only corrected does)."""
    ctrl = (scenario or paper_scenario()).controller
    if ctrl.family.firmware is None:
        have = [n for n in registry.names() if registry.get(n).firmware is not None]
        raise ValueError(f"controller.variant = {ctrl.variant!r}: the {ctrl.variant!r} controller "
                         "family declares no firmware support, so no firmware is generated for "
                         f"it (families with firmware support: {have})")
    return ctrl


def _structure(scenario_or_structure) -> ControllerStructure:
    if isinstance(scenario_or_structure, ControllerStructure):
        return scenario_or_structure
    return firmware_controller(scenario_or_structure).structure


# --------------------------------------------------------------------------- functions
def controller_step_function(scenario=None, name: str = "wip_controller_step") -> ca.Function:
    """(y, ref, a, dt, c) -> (tau, a_next) for the scenario's controller structure (or a
    ``ControllerStructure``); c = ``Controller.param_vector()`` is an input."""
    st = _structure(scenario)
    y = ca.SX.sym("y", 7)
    ref = ca.SX.sym("ref", 7)
    a = ca.SX.sym("a", st.n_adaptive)
    dt = ca.SX.sym("dt")
    c = ca.SX.sym("c", st.n_c)
    t = ca.SX.sym("t")
    tau, a_dot, _ = law(st, t, y, a, ref, c)
    if ca.depends_on(ca.vertcat(tau, a_dot), t):
        raise RuntimeError("the law depends on t: the step function needs a time input")
    return ca.Function(name, [y, ref, a, dt, c], [tau, a + dt * a_dot],
                       ["y", "ref", "a", "dt", "c"], ["tau", "a_next"])


def controller_init_function(scenario=None, name: str = "wip_controller_init") -> ca.Function:
    """(c) -> a0 = ``initial_adaptive(structure, c)``."""
    st = _structure(scenario)
    c = ca.SX.sym("c", st.n_c)
    return ca.Function(name, [c], [initial_adaptive(st, c)], ["c"], ["a0"])


def _load_plant(generated: Path | None, actuation=Actuation.WHEEL) -> ca.Function:
    """wip_plant of the derived model for the true ``actuation``: from ``generated`` (the
    directory `make derive` is writing) if given, else the installed model."""
    if generated is not None:
        suffix = "_body" if Actuation.parse(actuation, "vehicle.actuation") is Actuation.BODY else ""
        return ca.Function.load(str(Path(generated) / f"wip_plant{suffix}.casadi"))
    from wipcas.model import exported as model
    return model.plant("derived", actuation)


def plant_step_function(name: str = "wip_plant_step", plant: ca.Function | None = None) -> ca.Function:
    """(x, u, p, dt) -> x_next: one classical RK4 step of ``plant`` (default: the derived
    wheel-actuated wip_plant) with u held constant: ``casadi.simpleRK(f, 1, 4)``, the same
    RK4 as the continuous loop's fixed-step integrator (:mod:`wipcas.sim.closedloop`)."""
    f = plant or _load_plant(None)
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    dt = ca.SX.sym("dt")
    # simpleRK integrates f(x, q) with a constant q: here q = [u, p] (the held input)
    q = ca.SX.sym("q", 2 + len(PARAM_NAMES))
    xs = ca.SX.sym("xs", 7)
    rhs = ca.Function("f", [xs, q], [f(xs, q[:2], q[2:])])
    x_next = ca.simpleRK(rhs, 1, 4)(x, ca.vertcat(u, p), dt)
    return ca.Function(name, [x, u, p, dt], [x_next], ["x", "u", "p", "dt"], ["x_next"])


def reference_function(scenario=None, name: str = "wip_reference") -> ca.Function:
    """(t) -> ref[7]: the scenario's reference, its keys as constants."""
    f = (scenario or paper_scenario()).trajectory.function()
    t = ca.SX.sym("t")
    return ca.Function(name, [t], [f(t)], ["t"], ["ref"])


def functions(generated: Path | None = None, scenario=None, suffix: str = ""):
    """{file stem: [ca.Function, ...]}; C names get ``suffix`` (e.g. '_f32')."""
    sc = scenario or paper_scenario()
    plant = _load_plant(generated, sc.actuation)
    return {
        "wip_controller_step": [controller_step_function(sc, "wip_controller_step" + suffix),
                                controller_init_function(sc, "wip_controller_init" + suffix)],
        "wip_plant_step": [plant_step_function("wip_plant_step" + suffix, plant)],
        "wip_reference": [reference_function(sc, "wip_reference" + suffix)],
    }


# --------------------------------------------------------------------------- discrete loop
@dataclass
class DiscreteResult:
    """The sampled-data run of :func:`simulate_discrete`: sample times, plant states, held
    torques, adaptive states and references per sample, and how it ended (fell, diverged)."""

    t: np.ndarray          # (n+1,)  sample times k*dt
    x: np.ndarray          # (n+1, 7) plant state at t[k]
    tau: np.ndarray        # (n, 2)  torque applied over [t[k], t[k+1])
    a: np.ndarray          # (n+1, n_a) adaptive state at t[k]
    ref: np.ndarray        # (n, 7)  reference at t[k]
    fell: bool = False     # |theta| reached FALL_LIMIT (the arrays end at that sample)
    t_fall: float | None = None
    diverged: bool = False  # the state became non-finite (the arrays end before it)


@lru_cache(maxsize=8)
def _step_functions(structure: ControllerStructure, actuation: Actuation):
    return (controller_step_function(structure),
            plant_step_function(plant=_load_plant(None, actuation)))


def simulate_discrete(scenario=None, t_end: float = 20.0, dt: float = DT,
                      tau_max: float = math.inf, x0=None) -> DiscreteResult:
    """Sampled-data closed loop with the CasADi step functions the C is generated from.

    At t_k = k*dt: ref = wip_reference(t_k); (tau, a) = wip_controller_step(x, ref, a, dt, c)
    with c = ``Controller.param_vector()``; tau is clipped to [-tau_max, tau_max];
    x = wip_plant_step(x, tau, p_true, dt) (the true actuation's plant).
    Initial state: ``wipcas.sim.closedloop.initial_state(scenario)`` (or ``x0`` = [x (7), a (n_a)]).
    ``scenario`` may be a Params: the paper scenario on that vehicle, whose controller's
    nominal follows it.  The loop stops at a fall (|theta| >= pi/2: ``fell``, ``t_fall``)
    or when the state becomes non-finite (``diverged``); the arrays end there.
    Sensor noise is the continuous loop's (same seed, same held samples: the controller at t_k
    sees x(t_k) + the sample held at t_k; its period must be a multiple of ``dt``); a push
    adds ``push.theta_dot`` to theta_dot at t = push.t (a multiple of ``dt``).
    Arguments are validated (TypeError/ValueError naming the argument).
    """
    from wipcas.sim.closedloop import initial_state
    from wipcas.model.exported import PlantVariant
    from wipcas.model.params import Params
    from wipcas.sim.scenario import Scenario
    sc = paper_scenario() if scenario is None else scenario
    if isinstance(sc, Params):       # the nominal follows the vehicle (no silent mismatch);
        sc = Scenario.paper("corrected", vehicle=sc)   # another vehicle needs gains: an error
    if not isinstance(sc, Scenario):
        raise TypeError(f"simulate_discrete(scenario={sc!r}): expected a Scenario, a Params "
                        f"or None (got {type(sc).__name__})")
    dt = _positive_arg("dt", dt)
    t_end = _positive_arg("t_end", t_end)
    try:
        tau_max = validation.positive_or_inf("tau_max", tau_max)
    except ValueError:
        raise ValueError(f"simulate_discrete(tau_max={validation.show_value(tau_max)}): expected "
                         "a number > 0 (N m per wheel; math.inf for no limit)") from None
    n = int(round(t_end / dt))
    if n < 1 or n > 10**8:
        raise ValueError(f"simulate_discrete: t_end / dt = {t_end / dt:.3g} steps; expected "
                         "1 to 1e8 (t_end >= dt)")
    if sc.vehicle_model is not PlantVariant.DERIVED:
        raise ValueError("vehicle.model = 'printed': wip_plant_step is generated from the "
                         "derived plant only")
    noise, m_noise = None, 1
    if sc.noise.active:
        # the continuous loop's held noise (wipcas.sim.integration.noise_samples, same seed):
        # sample s holds on [s / rate_hz, (s + 1) / rate_hz); the controller at t_k measures
        # x(t_k) + sample floor(t_k rate_hz).  The period must be a multiple of dt.
        period = 1.0 / sc.noise.rate_hz
        m_noise = int(round(period / dt))
        if m_noise < 1 or abs(m_noise * dt - period) > 1e-9 * period:
            raise ValueError(f"noise.rate_hz = {sc.noise.rate_hz:g}: with simulate_discrete its "
                             f"period 1/rate_hz must be a multiple of dt = {dt:g} s (the noise is "
                             "held over whole samples)")
        noise = noise_samples(sc, n // m_noise + 1)
    kick_k = None
    if sc.push is not None:
        kick_k = int(round(sc.push.t / dt))
        if abs(kick_k * dt - sc.push.t) > 1e-9 * max(1.0, sc.push.t) or not 0 < kick_k <= n:
            raise ValueError(f"push.t = {sc.push.t:g}: with simulate_discrete it must be a "
                             f"multiple of dt = {dt:g} s within (0, t_end]")
    ctrl = firmware_controller(sc)
    F_c, F_p = _step_functions(ctrl.structure, sc.actuation)
    F_r = sc.trajectory.function()
    c = ctrl.param_vector()
    n_a = ctrl.n_adaptive
    if x0 is None:
        X0 = np.asarray(initial_state(sc), dtype=float)
    else:
        try:
            X0 = np.asarray(x0, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"simulate_discrete(x0=...): expected {7 + n_a} numbers "
                            f"[x (7), a ({n_a})], got {type(x0).__name__}") from None
        if X0.shape != (7 + n_a,):
            raise ValueError(f"simulate_discrete(x0=...): has shape {X0.shape}; expected "
                             f"({7 + n_a},) = [x (7), a ({n_a})]")
        if not np.all(np.isfinite(X0)):
            raise ValueError("simulate_discrete(x0=...): must be finite (NaN or inf at "
                             f"index {int(np.flatnonzero(~np.isfinite(X0))[0])})")
        if abs(X0[3]) >= FALL_LIMIT:
            raise ValueError(f"simulate_discrete(x0=...): theta = {X0[3]!r} must satisfy "
                             "|theta| < pi/2 (upright)")
    p = sc.vehicle.as_vector()
    xs = np.empty((n + 1, 7))
    as_ = np.empty((n + 1, n_a))
    taus = np.empty((n, 2))
    refs = np.empty((n, 7))
    x, a = X0[:7].copy(), X0[7:].copy()
    xs[0], as_[0] = x, a
    fell, t_fall, diverged = False, None, False
    for k in range(n):
        r = np.asarray(F_r(k * dt)).ravel()
        meas = x if noise is None else x + noise[min(k // m_noise, len(noise) - 1)]
        tau, a_next = F_c(meas, r, a, dt, c)
        tau = np.clip(np.asarray(tau).ravel(), -tau_max, tau_max)
        a = np.asarray(a_next).ravel()
        x = np.asarray(F_p(x, tau, p, dt)).ravel()
        if kick_k == k + 1:                     # the push: theta_dot jumps at t = push.t
            x = x.copy()
            x[6] += sc.push.theta_dot
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(a))):
            diverged, n = True, k
            break
        xs[k + 1], as_[k + 1], taus[k], refs[k] = x, a, tau, r
        if abs(x[3]) >= FALL_LIMIT:
            fell, t_fall, n = True, (k + 1) * dt, k + 1
            break
    xs, as_, taus, refs = xs[:n + 1], as_[:n + 1], taus[:n], refs[:n]
    return DiscreteResult(np.arange(n + 1) * dt, xs, taus, as_, refs, fell, t_fall, diverged)


def _positive_arg(name: str, value) -> float:
    if not validation.is_real(value):
        raise TypeError(f"simulate_discrete({name}={validation.show_value(value)}): expected a "
                        "number of seconds")
    x = validation.finite_float(value)
    if x is None or not x > 0:        # an int beyond the float range too (not OverflowError)
        raise ValueError(f"simulate_discrete({name}={validation.show_value(value)}): expected a "
                         "finite number > 0 (s)")
    return x
