"""The closed loop planner -> controllers -> plant, integrated by CasADi.

The plant states and every adaptive parameter vector Theta-hat form one ODE
state X = [x (7), a (n_adaptive)], integrated with ``cvodes`` (default) or the
fixed-step ``rk`` plugin, segment by segment on the output grid so that a fall
(|theta| >= pi/2), a divergence or an integrator failure stops the run with a
clear message instead of a hang.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from . import model
from .controllers import ControllerVariant
from .interrupt import guard, raise_if_interrupted
from .model import STATE_NAMES
from .scenario import CvodesMethod, IntegratorKind, Scenario
from .trajectory import REF_NAMES, initial_posture

FALL_ANGLE = math.pi / 2
DIVERGENCE_LIMIT = 1e6
SEGMENT_S = 1.0
FREEZE_MARGIN = 0.2


@dataclass
class SimResult:
    t: np.ndarray
    columns: dict            # name -> array over t
    fell: bool
    t_fall: float | None
    diverged: bool
    message: str
    wall_time_s: float
    scenario: Scenario = field(repr=False)

    @property
    def states(self) -> np.ndarray:
        """(N, 7) plant states on ``t``, columns in the order of ``STATE_NAMES``."""
        return np.column_stack([np.asarray(self.columns[n], dtype=float) for n in STATE_NAMES])

    @property
    def metrics(self) -> dict:
        """The scalar metrics of the run, as written to metrics.json (``outcome`` etc.)."""
        from .metrics import compute_metrics
        return compute_metrics(self)

    def plot(self) -> dict:
        """The run's figures, {name: matplotlib Figure} (see ``wipcas.figures.plot_all``)."""
        from .figures import plot_all
        return plot_all(self.columns, self.metrics)


class ClosedLoop:
    """Symbolic closed loop of a scenario (built once)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.ctrl = scenario.controller
        self.n_a = self.ctrl.n_adaptive
        t = ca.SX.sym("t")
        X = ca.SX.sym("X", 7 + self.n_a)
        x, a = X[:7], X[7:]
        ref = scenario.trajectory.function()(t)
        tau, a_dot, diag = self.ctrl.law(t, x, a, ref)
        p_true = ca.DM(scenario.vehicle.as_vector())
        xdot = model.plant(scenario.vehicle_model, scenario.actuation)(x, tau, p_true)
        self.rhs = ca.Function("wip_closed_loop", [t, X], [ca.vertcat(xdot, a_dot)], ["t", "X"], ["Xdot"])
        # diagnostics: references, controller signals, true f and g of the vehicle
        true = model.subsystems(scenario.vehicle_model, scenario.actuation)(x=x, p=p_true)
        truth = {k: true[k] for k in ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")}
        if self.ctrl.variant is ControllerVariant.CORRECTED:
            cv = self.ctrl.gains.c_v
            truth["f_s"] = truth["f_theta"] + cv * truth["f_v"]
            truth["g_s"] = truth["g_theta"] + cv * truth["g_v"]
        names = list(REF_NAMES) + list(diag) + ["tau_l", "tau_r"] + list(truth)
        exprs = [ref[i] for i in range(len(REF_NAMES))] + list(diag.values()) + [tau[0], tau[1]] + list(truth.values())
        self.diag_names = names
        self.diag = ca.Function("wip_diagnostics", [t, X], [ca.vertcat(*exprs)], ["t", "X"], ["diag"])

    def initial_state(self) -> np.ndarray:
        ini = self.scenario.initial
        X0, Y0, phi0 = initial_posture(self.scenario.trajectory, ini.x_e, ini.y_e, ini.phi_e)
        x0 = np.array([X0, Y0, phi0, ini.theta, ini.v, ini.omega, ini.theta_dot])
        return np.concatenate([x0, self.ctrl.initial_adaptive()])

    @lru_cache(maxsize=4)
    def segment_integrator(self, n_out: int) -> ca.Function:
        """Integrator over n_out output steps starting at tau = 0; the start time t0 enters as p.
        Built once per closed loop and segment length."""
        opts = self.scenario.sim
        tau_ = ca.SX.sym("tau")
        t0 = ca.SX.sym("t0")
        X = ca.SX.sym("X", 7 + self.n_a)
        # Freeze the state once the vehicle has fallen or diverged, so that one call over the
        # whole run never grinds through a meaningless post-fall motion.  The margin makes
        # the output grid see |theta| >= pi/2 before the freeze takes effect.
        alive = ca.logic_and(ca.fabs(X[3]) < FALL_ANGLE + FREEZE_MARGIN,
                             ca.mmax(ca.fabs(X)) < DIVERGENCE_LIMIT)
        ode = ca.if_else(alive, self.rhs(t0 + tau_, X), ca.DM.zeros(X.numel()))
        dae = {"x": X, "p": t0, "t": tau_, "ode": ode}
        grid = [opts.dt_out * (k + 1) for k in range(n_out)]
        if opts.integrator is IntegratorKind.CVODES:
            io = {"abstol": opts.atol, "reltol": opts.rtol, "max_num_steps": opts.max_steps,
                  "linear_multistep_method": opts.method.value}
            if opts.method is CvodesMethod.ADAMS:
                io["nonlinear_solver_iteration"] = "functional"
            return ca.integrator("F", "cvodes", dae, 0.0, grid, io)
        # number_of_finite_elements counts the RK steps over the whole grid (CasADi 3.8)
        n_fe = n_out * int(round(opts.dt_out / opts.rk_step))
        return ca.integrator("F", "rk", dae, 0.0, grid, {"number_of_finite_elements": n_fe})


def _events(ts_prev, th_prev, seg_t, out):
    """(kind, index, t_event) of the first fall or divergence in a block of output, or None."""
    bad = ~np.all(np.isfinite(out), axis=1) | (np.max(np.abs(out), axis=1) > DIVERGENCE_LIMIT)
    th = out[:, 3]
    fall_idx = np.flatnonzero(np.abs(th) >= FALL_ANGLE)
    if fall_idx.size and (not bad.any() or fall_idx[0] <= np.flatnonzero(bad)[0]):
        i = int(fall_idx[0])
        prev_t, prev_th = (ts_prev, th_prev) if i == 0 else (seg_t[i - 1], th[i - 1])
        frac = (FALL_ANGLE - abs(prev_th)) / max(abs(th[i]) - abs(prev_th), 1e-300)
        return "fell", i, float(prev_t + min(max(frac, 0.0), 1.0) * (seg_t[i] - prev_t))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return "diverged", i, float(seg_t[i])
    return None


def _integrate(cl: ClosedLoop, X0, t_start):
    """Integrate on the output grid, segment by segment (SEGMENT_S), so that a failure is
    located, the output before it is kept and the wall-clock budget is checked."""
    opts = cl.scenario.sim
    n_total = int(round(opts.t_end / opts.dt_out))
    ts, Xs = [0.0], [X0]
    status = {"fell": False, "t_fall": None, "diverged": False, "message": "completed"}

    def consume(seg_t, out):
        ev = _events(ts[-1], Xs[-1][3], seg_t, out)
        keep = len(seg_t) if ev is None else (ev[1] + 1 if ev[0] == "fell" else ev[1])
        ts.extend(seg_t[:keep])
        Xs.extend(out[:keep])
        if ev is None:
            return False
        if ev[0] == "fell":
            status.update(fell=True, t_fall=ev[2], message=f"fell at t = {ev[2]:.3f} s (|theta| reached pi/2)")
        else:
            status.update(diverged=True, message=(f"diverged at t = {ev[2]:.3f} s "
                                                  f"(state not finite or above {DIVERGENCE_LIMIT:g})"))
        return True

    grid = [opts.dt_out * (k + 1) for k in range(n_total)]
    per_seg = max(1, int(round(SEGMENT_S / opts.dt_out)))
    F = cl.segment_integrator(per_seg)
    X, k = X0, 0
    while k < n_total:
        n = min(per_seg, n_total - k)
        t0 = k * opts.dt_out
        Fk = F if n == per_seg else cl.segment_integrator(n)
        try:
            out = np.array(Fk(x0=X, p=t0)["xf"]).T
        except RuntimeError as err:
            raise_if_interrupted()   # a SIGINT inside the RHS is not an integrator failure
            status.update(diverged=True, message=(
                f"integrator {opts.integrator.value} failed between t = {t0:.3f} s and "
                f"t = {t0 + n * opts.dt_out:.3f} s: {str(err).splitlines()[-1][:200]}"))
            break
        if consume(grid[k:k + n], out):
            break
        X = out[-1]
        k += n
        if time.perf_counter() - t_start > opts.max_wall_s:
            status.update(diverged=True, message=(
                f"stopped at t = {ts[-1]:.3f} s: wall-clock budget sim.max_wall_s = "
                f"{opts.max_wall_s} s exceeded"))
            break
    return ts, Xs, status


@lru_cache(maxsize=8)
def closed_loop(scenario: Scenario) -> ClosedLoop:
    """The symbolic closed loop of a scenario, built once (scenarios are frozen)."""
    return ClosedLoop(scenario)


def simulate(scenario: Scenario) -> SimResult:
    """Run the scenario; never raises for a fall, a divergence or an integrator failure.
    A SIGINT raises KeyboardInterrupt (never a result)."""
    if not isinstance(scenario, Scenario):
        hint = (" (load a TOML file with wipcas.load_scenario(path) first)"
                if isinstance(scenario, (str, bytes)) or hasattr(scenario, "__fspath__") else "")
        raise TypeError(f"simulate(scenario={scenario!r}): expected a wipcas.Scenario, "
                        f"got {type(scenario).__name__}{hint}")
    t_start = time.perf_counter()
    cl = closed_loop(scenario)
    with guard():
        ts, Xs, st = _integrate(cl, cl.initial_state(), t_start)
    t = np.array(ts)
    Xa = np.array(Xs)
    D = np.array(cl.diag.map(len(t))(t, Xa.T)).T
    cols = {"t": t}
    for i, nme in enumerate(STATE_NAMES):
        cols[nme] = Xa[:, i]
    for i, nme in enumerate(cl.diag_names):
        cols[nme] = D[:, i]
    return SimResult(t, cols, st["fell"], st["t_fall"], st["diverged"], st["message"],
                     time.perf_counter() - t_start, scenario)
