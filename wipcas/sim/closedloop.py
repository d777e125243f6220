"""The closed loop planner -> controllers -> plant, built once per structure (docs/core.md).

A **structure** is (controller structure, plant model, true actuation, trajectory kind).
For each one the closed loop is built once, with everything a user may vary between
runs as the input ``P``:

    X = [x (7), a (n_a)]                                   state
    P = [p_true (10), c (n_c), k (n_k), torque_limit, h]   :func:`pack` (the one place)
    n (7)                                                  held sensor noise

* ``rhs(t, X, P) -> Xdot`` (no noise) and ``rhs_noisy(t, X, P, n)``: the plant (12), (13),
  (16)-(18) of the true vehicle driven by the law of the controller's family
  (``wipcas.control.registry``; measured state y = x + n), tau = clip(tau_law, +-torque_limit).
* ``diag(t, X, P, n) -> D``: the columns of :data:`ClosedLoop.diag_names` (references,
  controller signals, applied torques, the true vehicle's f and g).
* ``step(Z, P, U) -> (Z', P, D)``: one classical RK4 step (``casadi.simpleRK``) of length
  ``h``, Z = [step index j, X], U = [n (7), theta_dot kick]; the state is frozen once
  |theta| passed pi/2 + FREEZE_MARGIN or the plant state left 1e6; D = diag at the step's
  start (shares its sub-expressions with the first RK stage).
* ``chunk_big`` / ``chunk_small``: ``step`` accumulated over CHUNK_BIG / CHUNK_SMALL steps
  (``mapaccum``; Z and P are carried through the accumulator, U has one column per step).

These functions are code-generated and compiled once (``wipcas.sim.compiler``).  The drivers
that run them are the registry ``wipcas.sim.integrators`` (rk, cvodes, dopri5, rk43); the loop
object owns its compiled functions, engines and per-thread buffers (:meth:`ClosedLoop.clear`).
:func:`wipcas.sim.run.simulate` and :func:`~wipcas.sim.run.simulate_batch` are the entry points.
"""
from __future__ import annotations

import hashlib
import math
import threading
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from wipcas.model import exported as model
from wipcas.control.controllers import ControllerStructure, law
from wipcas.model.exported import STATE_NAMES, Actuation, PlantVariant
from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.model.params import PARAM_NAMES
from wipcas.control.trajectory import (REF_NAMES, TrajectoryKind, start_posture, key_names,
                                       trajectory_function)

FREEZE_MARGIN = 0.2
CHUNK_BIG = 1000
CHUNK_SMALL = 50
TRUTH_NAMES = ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")


# --------------------------------------------------------------------------- structure and P
@dataclass(frozen=True)
class Structure:
    """What fixes the graph of the closed loop; everything else is in P."""

    controller: ControllerStructure
    plant: PlantVariant
    actuation: Actuation
    trajectory: TrajectoryKind


def structure_of(scenario) -> Structure:
    """The :class:`Structure` of a scenario: what its closed-loop graph depends on."""
    return Structure(scenario.controller.structure, scenario.vehicle_model, scenario.actuation,
                     scenario.trajectory.kind)


@dataclass(frozen=True)
class Layout:
    """Names and slices of the entries of P."""

    names: tuple[str, ...]
    slices: dict = field(hash=False, compare=False)

    @property
    def size(self) -> int:
        """Number of entries of P."""
        return len(self.names)


@lru_cache(maxsize=None)
def layout(structure: Structure) -> Layout:
    parts = [("p_true", [f"vehicle.{k}" for k in PARAM_NAMES]),
             ("c", structure.controller.param_names()),
             ("k", [f"trajectory.{k}" for k in key_names(structure.trajectory)]),
             ("torque_limit", ["torque_limit"]),
             ("h", ["rk_step"])]
    names, slices, i = [], {}, 0
    for part, entries in parts:
        slices[part] = slice(i, i + len(entries))
        names.extend(entries)
        i += len(entries)
    return Layout(tuple(names), slices)


def pack(scenario, c=None) -> np.ndarray:
    """P of a scenario (see :func:`layout` for the names); ``c``: the controller's
    ``param_vector()`` if the caller has it already (a batch of one controller)."""
    ctrl = scenario.controller
    return np.concatenate([scenario.vehicle.as_vector(), ctrl.param_vector() if c is None else c,
                           scenario.trajectory.param_vector(),
                           [ctrl.torque_limit, scenario.sim.rk_step]])


def unpack(structure: Structure, P) -> dict[str, np.ndarray]:
    """{part: values} of a P vector (the inverse of :func:`pack`)."""
    lay = layout(structure)
    P = np.asarray(P, dtype=float).ravel()
    if P.size != lay.size:
        raise ValueError(f"P: expected {lay.size} entries {list(lay.names)}, got {P.size}")
    return {part: P[s] for part, s in lay.slices.items()}


def initial_state(scenario, a0=None) -> np.ndarray:
    """X(0) = [x(0), a(0)]: posture from the posture error (19) at t = 0, tilt and rates from
    ``scenario.initial``, adaptive parameters from ``Controller.initial_adaptive`` (or
    ``a0``, its value, if the caller has it already)."""
    ini = scenario.initial
    X0, Y0, phi0 = start_posture(scenario.trajectory, ini.x_e, ini.y_e, ini.phi_e)
    x0 = np.array([X0, Y0, phi0, ini.theta, ini.v, ini.omega, ini.theta_dot])
    return np.concatenate([x0, scenario.controller.initial_adaptive() if a0 is None else a0])


# --------------------------------------------------------------------------- the closed loop
class ClosedLoop:
    """The CasADi functions of one structure (built once; see the module docstring)."""

    def __init__(self, structure: Structure):
        if not isinstance(structure, Structure):
            raise TypeError(f"ClosedLoop({type(structure).__name__}): expected a Structure; use "
                            "closed_loop(structure_of(scenario)), and initial_state(scenario) "
                            "for X(0)")
        self.structure = structure
        cs = structure.controller
        self.n_a = cs.n_adaptive
        self.nx = 7 + self.n_a
        lay = layout(structure)
        self.layout = lay
        # deterministic across processes (Python's str hash is not): names the C functions
        self.tag = "wcl_" + hashlib.sha256(repr(structure).encode()).hexdigest()[:12]

        t = ca.SX.sym("t")
        X = ca.SX.sym("X", self.nx)
        P = ca.SX.sym("P", lay.size)
        n = ca.SX.sym("n", 7)
        s = lay.slices
        p_true, c, k = P[s["p_true"]], P[s["c"]], P[s["k"]]
        limit = P[s["torque_limit"]]
        x, a = X[:7], X[7:]
        ref = trajectory_function(structure.trajectory)(t, k)
        tau_law, a_dot, diag = law(cs, t, x + n, a, ref, c)
        tau = ca.fmin(ca.fmax(tau_law, -limit), limit)          # saturation after the law
        xdot = model.plant(structure.plant, structure.actuation)(x, tau, p_true)
        Xdot = ca.vertcat(xdot, a_dot)
        true = model.subsystems(structure.plant, structure.actuation)(x=x, p=p_true)
        truth = {name: true[name] for name in TRUTH_NAMES}
        family = cs.family
        if family.diagnostics is not None and tuple(diag) != family.diagnostics:
            raise ValueError(f"controller family {family.name!r}: its law returned the "
                             f"diagnostics {list(diag)}, it declares {list(family.diagnostics)}")
        if family.truth_columns is not None:       # e.g. the composite f_s, g_s of corrected
            truth.update(family.truth_columns(cs, truth, c))
        self.diag_names = (list(REF_NAMES) + list(diag) + ["tau_l", "tau_r"] + list(truth))
        D = ca.vertcat(ref, *diag.values(), tau, *truth.values())

        self.rhs_noisy = ca.Function(f"{self.tag}_rhs", [t, X, P, n], [Xdot],
                                     ["t", "X", "P", "n"], ["Xdot"])
        self.rhs = ca.Function("wip_closed_loop", [t, X, P], [self.rhs_noisy(t, X, P, ca.DM.zeros(7))],
                               ["t", "X", "P"], ["Xdot"])
        self.diag = ca.Function(f"{self.tag}_diag", [t, X, P, n], [D], ["t", "X", "P", "n"], ["D"])
        self.n_diag = len(self.diag_names)
        self._local = threading.local()      # per-thread buffers and integrators (drivers')
        self._engines = {}                   # driver-owned engines built once per loop

    # ---------------------------------------------------------------- caches
    def thread_cache(self, name: str) -> dict:
        """This thread's cache ``name`` of this closed loop (a dict the drivers fill with
        their FunctionBuffers and integrators; freed with the thread or by :meth:`clear`)."""
        caches = getattr(self._local, "caches", None)
        if caches is None:
            caches = self._local.caches = {}
        return caches.setdefault(name, {})

    def engine(self, name: str, build):
        """The engine ``name`` of this loop (``build(self)`` once; e.g. the dopri5 library)."""
        eng = self._engines.get(name)
        if eng is None:
            eng = self._engines[name] = build(self)
        return eng

    def clear(self) -> None:
        """Forget the compiled functions, engines and the calling thread's buffers (tests;
        the next run rebuilds them through the compile cache)."""
        for name in ("compiled", "compiled_cvodes", "step", "chunks_vm"):
            self.__dict__.pop(name, None)
        self._engines.clear()
        self._local = threading.local()

    # ---------------------------------------------------------------- fixed step
    @cached_property
    def step(self) -> ca.Function:
        """One RK4 step (casadi.simpleRK) with freeze, kick and the diagnostics at its start."""
        P = ca.SX.sym("P", self.layout.size)
        h = P[self.layout.slices["h"]]
        # simpleRK integrates an autonomous f(x, p): carry the time as a state
        tX = ca.SX.sym("tX", 1 + self.nx)
        q = ca.SX.sym("q", self.layout.size + 7)
        f = ca.Function("f", [tX, q], [ca.vertcat(1, self.rhs_noisy(tX[0], tX[1:], q[:-7], q[-7:]))])
        rk4 = ca.simpleRK(f, 1, 4)
        Z = ca.SX.sym("Z", 1 + self.nx)
        U = ca.SX.sym("U", 8)
        j, X, n, kick = Z[0], Z[1:], U[:7], U[7]
        t = j * h
        X_rk = rk4(ca.vertcat(t, X), ca.vertcat(P, n), h)[1:]
        alive = ca.logic_and(ca.fabs(X[3]) < FALL_ANGLE + FREEZE_MARGIN,
                             ca.sumsqr(X[:7]) < DIVERGENCE_LIMIT ** 2)
        X_next = ca.if_else(alive, X_rk, X)
        X_next = ca.vertcat(X_next[:6], X_next[6] + kick, X_next[7:])
        D = self.diag(t, X, P, n)
        return ca.Function(f"{self.tag}_step", [Z, P, U], [ca.vertcat(j + 1, X_next), P, D],
                           ["Z", "P", "U"], ["Z_next", "P_next", "D"], {"cse": True})

    def chunk(self, n_steps: int, name: str) -> ca.Function:
        """``n_steps`` steps: (Z0, P, U[8 x n]) -> (Z[nz x n] after each step, D[nd x n] at
        each step's start)."""
        acc = self.step.mapaccum(f"{self.tag}_{name}_acc", n_steps, [0, 1], [0, 1])
        Z0 = ca.MX.sym("Z0", 1 + self.nx)
        P = ca.MX.sym("P", self.layout.size)
        U = ca.MX.sym("U", 8, n_steps)
        Zs, _, Ds = acc(Z0, P, U)
        return ca.Function(f"{self.tag}_{name}", [Z0, P, U], [Zs, Ds], ["Z0", "P", "U"], ["Z", "D"])

    @cached_property
    def chunks_vm(self) -> dict[int, ca.Function]:
        return {CHUNK_BIG: self.chunk(CHUNK_BIG, "chunk_big"),
                CHUNK_SMALL: self.chunk(CHUNK_SMALL, "chunk_small")}

    @cached_property
    def compiled(self) -> dict | None:
        """{size: compiled chunk} or None (no compiler: the virtual machine is used)."""
        from wipcas.sim.compiler import compiled
        lib = compiled(list(self.chunks_vm.values()), self.tag)
        return None if lib is None else {size: lib[f.name()] for size, f in self.chunks_vm.items()}

    @cached_property
    def compiled_cvodes(self) -> dict | None:
        """{"rhs", "diag"} compiled for the cvodes driver (the library also holds the
        Jacobian of rhs, which cvodes needs), or None."""
        from wipcas.sim.compiler import compiled
        lib = compiled([self.rhs_noisy, self.rhs_noisy.jacobian(), self.diag], self.tag + "_cv")
        return None if lib is None else {"rhs": lib[self.rhs_noisy.name()],
                                         "diag": lib[self.diag.name()]}

    def chunks(self, vm: bool = False) -> dict[int, ca.Function]:
        """The whole-run RK functions by chunk size: compiled, or on CasADi's virtual
        machine when ``vm`` or when no C compiler is available."""
        lib = None if vm else self.compiled
        return self.chunks_vm if lib is None else lib


@lru_cache(maxsize=16)
def closed_loop(structure: Structure) -> ClosedLoop:
    """The closed loop of a structure, built once per process (``closed_loop.cache_clear()``
    and :meth:`ClosedLoop.clear` reset it for tests)."""
    return ClosedLoop(structure)


# --------------------------------------------------------------------------- entry points
