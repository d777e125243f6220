"""Experiment design for identification (issue 19): ``wipcas experiment``.

An identification run on the real robot: the tuned controller balances and follows the
scenario's reference while a *multisine* is added to the wheel torques it commands,

    tau_l = tau_ctrl_l + e_c(t) + e_d(t),   tau_r = tau_ctrl_r + e_c(t) - e_d(t),
    e_c(t) = a_c sum_k sin(2 pi f_k t + phi_k),   e_d likewise with a_d and other phases,

f_k log-spaced from ``f_lo`` to ``f_hi`` (Schroeder phases phi_k = -pi k (k - 1) / K,
which keep the crest factor low; the differential signal uses the frequencies in reverse
order, so the common and differential inputs are uncorrelated), faded in over ``ramp_s``.  The common part
excites pitch and forward motion, the differential one yaw.  ``f_hi`` is set above the
vehicle's unstable pole omega0 / (2 pi), where the pendulum's inertias show.

The loop is sampled-data at the log rate ``dt``: the controller step of
:func:`wipcas.sim.discrete.controller_step_function` (the firmware's CasADi step) on the true
state, the excitation added, the sum held over the sample (clipped to the torque limit) and
the derived plant integrated by ``substeps`` RK4 steps (:func:`wipcas.sim.discrete.
plant_step_function`).  So the logged torque is exactly the torque applied, as on a robot
that logs its commands.  ``safe_amplitudes`` halves the amplitudes until the simulated
tilt stays within ``tilt_limit``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import casadi as ca
import numpy as np

from wipcas.model.exported import STATE_NAMES
from wipcas.model.params import Params
from wipcas.sim.closedloop import initial_state
from wipcas.sim.scenario import Initial
from wipcas.model import exported
from wipcas.sim.discrete import controller_step_function, plant_step_function

#: most halvings of the amplitudes :func:`safe_amplitudes` tries
MAX_HALVINGS = 8


@dataclass(frozen=True)
class ExperimentSpec:
    """The excitation (the ``[experiment]`` section of EXP.toml; every field explicit)."""

    duration_s: float
    """Length of the run, s."""
    dt: float
    """Sample (controller and log) period, s."""
    amp_common: float
    """Amplitude a_c of each sine of the common-mode multisine, N*m per wheel."""
    amp_diff: float
    """Amplitude a_d of each sine of the differential multisine, N*m per wheel."""
    f_lo: float
    """Lowest frequency, Hz."""
    f_hi: float
    """Highest frequency, Hz."""
    n_freq: int
    """Number of sines in each multisine."""
    tilt_limit: float
    """Largest |theta| the run may reach, rad (checked in simulation)."""
    ramp_s: float = 2.0
    """The excitation fades in over this long (raised cosine), s (>= 0)."""
    substeps: int = 5
    """RK4 steps per sample of the simulated plant."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("n_freq", "substeps"):
                if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1000:
                    raise ValueError(f"[experiment].{f.name} = {v!r}: must be an integer from 1 to 1000")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"[experiment].{f.name} = {v!r}: must be a finite number")
            lo = 0.0
            if v < lo or (v == 0 and f.name not in ("amp_common", "amp_diff", "ramp_s")):
                raise ValueError(f"[experiment].{f.name} = {v!r}: must be > 0"
                                 + (" (or 0: no excitation)" if f.name.startswith("amp") else ""))
            object.__setattr__(self, f.name, float(v))
        if not self.f_lo < self.f_hi:
            raise ValueError(f"[experiment].f_lo = {self.f_lo}: must be below f_hi = {self.f_hi}")
        if self.f_hi >= 0.5 / self.dt:
            raise ValueError(f"[experiment].f_hi = {self.f_hi}: must be below the Nyquist "
                             f"frequency 1/(2 dt) = {0.5 / self.dt:g} Hz")
        if not self.tilt_limit < math.pi / 2:
            raise ValueError(f"[experiment].tilt_limit = {self.tilt_limit}: must be < pi/2 rad")
        n = self.duration_s / self.dt
        if not 10 <= n <= 1_000_000:
            raise ValueError(f"[experiment].duration_s = {self.duration_s}: gives {n:.3g} samples "
                             f"of dt = {self.dt}; 10 to 1,000,000 are allowed")

    @property
    def n_samples(self) -> int:
        """Number of log samples: duration_s / dt + 1."""
        return int(round(self.duration_s / self.dt)) + 1

    def as_dict(self) -> dict:
        """The spec as {field name: value}, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def scaled(self, factor: float) -> "ExperimentSpec":
        """The same experiment with both excitation amplitudes (amp_common, amp_diff) times ``factor``."""
        d = self.as_dict()
        d["amp_common"] *= factor
        d["amp_diff"] *= factor
        return ExperimentSpec(**d)


def default_spec(vehicle: Params, omega0: float, duration_s: float = 30.0, dt: float = 0.01,
                 tilt_limit: float = 0.25) -> ExperimentSpec:
    """A starting excitation for ``vehicle`` (``omega0``: its unstable pole, 1/s): 0.1 Hz to
    3 omega0 / (2 pi) (below Nyquist), common amplitude 0.5 * m_p g l * tilt_limit / 2 (half
    the torque that holds the pendulum at the tilt limit, per wheel), differential half of
    it; :func:`safe_amplitudes` then scales it down until the tilt stays within the limit."""
    f_hi = min(3.0 * omega0 / (2 * math.pi), 0.4 / dt)
    amp = 0.5 * vehicle.m_p * vehicle.g * vehicle.l * tilt_limit / 2
    return ExperimentSpec(duration_s=duration_s, dt=dt, amp_common=amp, amp_diff=0.5 * amp,
                          f_lo=0.1, f_hi=f_hi, n_freq=12, tilt_limit=tilt_limit)


def multisine(spec: ExperimentSpec, t: np.ndarray) -> np.ndarray:
    """(N, 2) excitation torques [e_l, e_r] at the times ``t`` (module docstring)."""
    K = spec.n_freq
    f = np.geomspace(spec.f_lo, spec.f_hi, K) if K > 1 else np.array([spec.f_lo])
    k = np.arange(1, K + 1)
    phase = -math.pi * k * (k - 1) / K
    e_c = spec.amp_common * np.sin(2 * np.pi * np.outer(t, f) + phase).sum(axis=1)
    e_d = spec.amp_diff * np.sin(2 * np.pi * np.outer(t, f[::-1]) + phase).sum(axis=1)
    fade = (np.ones_like(t) if spec.ramp_s == 0 else
            0.5 - 0.5 * np.cos(np.pi * np.clip(t / spec.ramp_s, 0.0, 1.0)))
    return np.column_stack([e_c + e_d, e_c - e_d]) * fade[:, None]


@dataclass
class ExperimentRun:
    """A simulated identification run: the log's columns (true states, no noise) and whether
    it stayed within the tilt limit."""

    t: np.ndarray
    x: np.ndarray          # (N, 7) state at t_k
    tau: np.ndarray        # (N, 2) torque applied over [t_k, t_k+1) (last row repeats)
    max_tilt: float
    fell: bool

    def columns(self, noise: dict | None = None, seed: int = 0) -> dict:
        """{name: values} of a log: t, tau_l, tau_r and the states, with Gaussian noise of
        ``noise[name]`` standard deviation (SI units) added (numpy default_rng(seed))."""
        rng = np.random.default_rng(seed)
        out = {"t": self.t, "tau_l": self.tau[:, 0], "tau_r": self.tau[:, 1]}
        for i, n in enumerate(STATE_NAMES):
            s = float((noise or {}).get(n, 0.0))
            out[n] = self.x[:, i] + (rng.normal(0.0, s, self.t.size) if s > 0 else 0.0)
        return out


    def raw_columns(self, vehicle: Params, actuation, imu_height: float, encoder_cpr: float,
                    noise: dict | None = None, seed: int = 0, substeps: int = 5,
                    bias: dict | None = None) -> dict:
        """{name: values} of the raw sensors along the run: ``gyro_*``, ``accel_*``
        (wip_imu at ``imu_height`` m, xdot from wip_plant under the applied torque, Gaussian
        noise ``noise[name]`` std and a constant ``bias[name]`` added) and ``enc_l``,
        ``enc_r`` (the integral of wip_encoders over each sample interval, by ``substeps``
        RK4 steps from the run's own state -- the same scheme as the run -- accumulated and
        floored to whole counts of ``encoder_cpr`` per revolution).  ``vehicle`` is the
        vehicle the run was simulated on."""
        from wipcas.analysis.identify import TORQUE, interval_function
        from wipcas.model.exported import Actuation, PlantVariant
        act = Actuation.parse(actuation, "vehicle.actuation")
        p = vehicle.as_vector()
        P = np.concatenate([p, [imu_height], np.zeros(3)])      # no bias: added below
        f, imu = exported.plant("derived", act), exported.imu()
        N = self.t.size
        xd = np.asarray(f.map(N)(self.x.T, self.tau.T, p))
        gyro, accel = (np.asarray(v) for v in imu.map(N)(self.x.T, xd, p, imu_height))
        F = interval_function(PlantVariant.DERIVED, act, substeps, TORQUE, 2)
        Z = np.vstack([self.x[:-1].T, np.zeros((2, N - 1))])
        U = np.vstack([self.tau[:-1].T, np.diff(self.t)[None, :]])
        inc = np.asarray(F.map(N - 1)(Z, U, P))[7:]
        ang = np.hstack([np.zeros((2, 1)), np.cumsum(inc, axis=1)])
        rng = np.random.default_rng(seed)
        out = {"t": self.t, "tau_l": self.tau[:, 0], "tau_r": self.tau[:, 1]}
        for i, n in enumerate(("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")):
            y = (gyro if i < 3 else accel)[i % 3].copy()
            s = float((noise or {}).get(n, 0.0))
            out[n] = y + float((bias or {}).get(n, 0.0)) + (rng.normal(0.0, s, N) if s > 0 else 0.0)
        for i, n in enumerate(("enc_l", "enc_r")):
            out[n] = np.floor(ang[i] * encoder_cpr / (2 * math.pi))
        return out


def _loop(scenario, substeps: int) -> ca.Function:
    ctrl = scenario.controller
    Fc = controller_step_function(ctrl.structure)
    Fp = plant_step_function(plant=exported.plant("derived", scenario.actuation))
    n_a = ctrl.n_adaptive
    Z = ca.SX.sym("Z", 7 + n_a)
    col = ca.SX.sym("col", 7 + 2 + 1)          # ref (7), excitation (2), dt
    c = ca.SX.sym("c", ctrl.structure.n_c)
    p = ca.SX.sym("p", 10)
    lim = ca.SX.sym("lim")
    x, a = Z[:7], Z[7:]
    ref, exc, dt = col[:7], col[7:9], col[9]
    tau_c, a_next = Fc(x, ref, a, dt, c)
    tau = ca.fmin(ca.fmax(tau_c + exc, -lim), lim)
    h = dt / substeps
    xn = x
    for _ in range(substeps):
        xn = Fp(xn, tau, p, h)
    alive = ca.fabs(x[3]) < math.pi / 2
    Zn = ca.if_else(alive, ca.vertcat(xn, a_next), Z)
    step = ca.Function("wip_exp_step", [Z, col, c, p, lim], [Zn, tau])
    return step


def experiment_scenario(scenario):
    """The scenario of an identification run: the controller re-tuned as the ``lqr`` variant
    for the scenario's nominal vehicle (:func:`wipcas.design.tune.design_for`; a fixed
    state feedback: the adaptive ``corrected`` controller learns to cancel an added torque,
    which removes the excitation), started :func:`at_rest`."""
    from wipcas.control.controllers import ControllerVariant
    from wipcas.design import tune
    d = tune.design_for(scenario, variant=ControllerVariant.LQR)
    return at_rest(tune.tuned_scenario(scenario, d.gains, ControllerVariant.LQR))


def at_rest(scenario):
    """The scenario started at rest on its reference (no posture error, upright, still): the
    identification run's information then comes from the excitation, not a transient."""
    return replace(scenario, initial=Initial(x_e=0.0, y_e=0.0, phi_e=0.0, theta=0.0, v=0.0,
                                             omega=0.0, theta_dot=0.0))


def simulate_experiment(scenario, spec: ExperimentSpec, vehicle: Params | None = None) -> ExperimentRun:
    """Run the excitation on ``vehicle`` (default: the scenario's true vehicle) under the
    scenario's controller; initial state from the scenario (see :func:`at_rest`)."""
    p = (vehicle or scenario.vehicle).as_vector()
    N = spec.n_samples
    t = np.arange(N) * spec.dt
    ref = scenario.trajectory.function().map(N)(t.reshape(1, -1))
    cols = np.vstack([np.asarray(ref), multisine(spec, t).T, np.full((1, N), spec.dt)])
    step = _loop(scenario, spec.substeps)
    acc = step.mapaccum("wip_exp_run", N)
    ctrl = scenario.controller
    Z0 = initial_state(scenario)
    Zs, taus = acc(Z0, cols, ctrl.param_vector(), p, ctrl.torque_limit)
    Zs = np.asarray(Zs)
    x = np.vstack([Z0[:7], Zs[:7, :-1].T])
    tau = np.asarray(taus).T
    theta = np.abs(x[:, 3])
    ok = np.isfinite(x).all(axis=1) & (theta < math.pi / 2)
    fell = not bool(ok.all())
    max_tilt = float(np.max(np.where(np.isfinite(theta), theta, np.inf)))
    return ExperimentRun(t, x, tau, max_tilt, fell)


def safe_amplitudes(scenario, spec: ExperimentSpec, vehicle: Params | None = None):
    """(spec, run): ``spec`` with its amplitudes halved until the simulated run keeps
    max|theta| below ``tilt_limit`` (ValueError if that never happens in MAX_HALVINGS)."""
    for _ in range(MAX_HALVINGS + 1):
        run = simulate_experiment(scenario, spec, vehicle)
        if not run.fell and run.max_tilt < spec.tilt_limit:
            return spec, run
        spec = spec.scaled(0.5)
    raise ValueError(f"[experiment]: even with the amplitudes halved {MAX_HALVINGS} times the "
                     f"simulated run tilts to {run.max_tilt:.3g} rad > tilt_limit = "
                     f"{spec.tilt_limit:g} rad (the controller itself does not hold the vehicle "
                     "this closely: tune it, or raise tilt_limit)")
