"""A closed-loop scenario: the true vehicle, the controller and what it believes,
the reference, the initial condition and the simulation options.  Frozen; built
from a TOML file by ``wipcas.io.config`` or directly in Python."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

from wipcas.control import registry
from wipcas.control.controllers import Controller
from wipcas.model.exported import STATE_NAMES, Actuation, PlantVariant
from wipcas.base import validation
from wipcas.model.params import Params
from wipcas.model.motors import MotorParams
from wipcas.model.sensors import Sensors
from wipcas.control.estimator import EstimatorKind
from wipcas.control.trajectory import Trajectory, make_trajectory
from wipcas.base.options import Option
from wipcas.sim import integrators
from wipcas.sim.integrators import IntegratorKind
from wipcas.sim.integrators.cvodes import (ATOL_RANGE, MAX_STEPS_LIMIT, RTOL_RANGE,  # noqa: F401 (re-exported)
                                          CvodesMethod, check_max_steps, check_tolerances)


class Implementation(Option):
    """``[controller] implementation``: what computes the torques (issue 17)."""

    MODEL = "model"         # the CasADi law inside the continuous loop (the default)
    FIRMWARE = "firmware"   # the generated C of `wipcas codegen`, sampled at FIRMWARE_DT (SIL)
    QEMU = "qemu"           # its Cortex-M4F build under QEMU, lock-step with the host plant (HIL rehearsal)

    @property
    def is_firmware(self) -> bool:
        """True for the implementations that run the generated C (firmware, qemu)."""
        return self is not Implementation.MODEL


class Precision(Option):
    """``[controller] precision`` of the firmware build (``-DWIP_SINGLE=1`` or ``0``)."""

    SINGLE = "single"       # float, as on the Cortex-M4F (default)
    DOUBLE = "double"


#: sample time of the firmware, s: the one definition (wipcas.sim.discrete.DT, the generated
#: default of `wipcas codegen` and the firmware-in-the-loop sample time)
FIRMWARE_DT = 1e-3


def _short(value, n: int = 60) -> str:
    return validation.show_value(value, n)


_positive = validation.positive
_nonnegative = validation.nonnegative
_finite = validation.finite


#: Bounds of what a configuration may demand (issue 10): the output grid is allocated in full.
MAX_OUTPUT_POINTS = 1_000_000
@dataclass(frozen=True)
class SimOptions:
    """How a run is integrated and reported (``[sim]``): duration, output grid, integrator
    and its settings, budgets and the settle dwell.  Validated at construction."""

    t_end: float = 20.0
    """Simulated time, s."""
    dt_out: float = 0.01
    """Output grid step, s."""
    integrator: IntegratorKind = IntegratorKind.DOPRI5
    """A name of the registry ``wipcas.sim.integrators``: ``dopri5`` (default; adaptive
    Dormand-Prince 5(4) in C at rtol/atol), ``rk43`` (the same C driver with the adaptive
    RK4(3) pair: fewer evaluations where every step ends on a noise sample), ``rk`` (fixed
    step rk_step, compiled) or ``cvodes`` (docs/integrators.md)."""
    method: CvodesMethod = CvodesMethod.ADAMS
    """cvodes linear multistep method."""
    rtol: float = 1e-6
    """Relative tolerance of cvodes, dopri5 and rk43."""
    atol: float = 1e-8
    """Absolute tolerance of cvodes, dopri5 and rk43."""
    rk_step: float = 0.01
    """Fixed step of the rk integrator, s (must divide dt_out).  10 ms keeps the error on
    theta below 1e-9 rad on the paper scenario (README, "Integrators")."""
    max_steps: int = 100000
    """cvodes / dopri5 / rk43 step budget per output interval (a failing integrator stops, never hangs)."""
    max_wall_s: float = 300.0
    """Wall-clock budget for the whole run, s."""
    settle_dwell_s: float = 2.0
    """A run is settled only if it stays in the settling band for at least this long
    to the end of the run, s (>= 0; see wipcas.sim.metrics)."""

    def __post_init__(self):
        for name in ("t_end", "dt_out", "rtol", "atol", "rk_step", "max_wall_s"):
            object.__setattr__(self, name, _positive(f"sim.{name}", getattr(self, name)))
        object.__setattr__(self, "settle_dwell_s", _nonnegative("sim.settle_dwell_s", self.settle_dwell_s))
        object.__setattr__(self, "integrator", IntegratorKind.parse(self.integrator, "sim.integrator"))
        object.__setattr__(self, "method", CvodesMethod.parse(self.method, "sim.method"))
        check_max_steps(self.max_steps)
        check_tolerances(self.rtol, self.atol)
        if self.dt_out > self.t_end:
            raise ValueError(f"sim.dt_out = {self.dt_out}: must not exceed sim.t_end = {self.t_end}")
        n_out = self.t_end / self.dt_out
        if not n_out <= MAX_OUTPUT_POINTS:
            raise ValueError(f"sim.t_end = {self.t_end:g} with sim.dt_out = {self.dt_out:g} asks for "
                             f"{n_out:.3g} output points; at most {MAX_OUTPUT_POINTS:,} are allowed "
                             "(the output grid is kept in memory): raise dt_out or shorten t_end")
        if abs(n_out - round(n_out)) > 1e-9 * max(1.0, n_out):
            lo, hi = math.floor(n_out) * self.dt_out, math.ceil(n_out) * self.dt_out
            raise ValueError(f"sim.t_end = {self.t_end:g}: must be a whole multiple of sim.dt_out = "
                             f"{self.dt_out:g} (the output grid would end at "
                             f"{round(n_out) * self.dt_out:g} s); e.g. t_end = {lo:g} or {hi:g}")
        integrators.options(self)          # the integrator's own options, validated

    @property
    def integrator_options(self):
        """The frozen options of ``integrator`` (its registry module's ``Options``)."""
        return integrators.options(self)


@dataclass(frozen=True)
class Initial:
    """Initial condition: posture error (19) with respect to the reference at t = 0,
    tilt and velocities.  Defaults: Section 6, q_e(0) = [-0.05, 0, pi/24], theta(0) = 0.15,
    v = omega = theta' = 0.  (Section 6 also lists phi(0) = 0.01, which contradicts
    phi_e(0) = pi/24; the posture error is used.)"""

    x_e: float = -0.05
    y_e: float = 0.0
    phi_e: float = math.pi / 24
    theta: float = 0.15
    v: float = 0.0
    omega: float = 0.0
    theta_dot: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _finite(f"initial.{f.name}", getattr(self, f.name)))
        validation.upright("initial.theta", self.theta)


@dataclass(frozen=True)
class Noise:
    """Sensor noise on the controller's measurement y (the plant is not disturbed).

    Each state's noise is Gaussian with standard deviation ``<state>`` (units of the state:
    m, m, rad, rad, m/s, rad/s, rad/s; 0 = none), drawn at ``rate_hz`` from a
    ``numpy.random.default_rng(seed)`` stream and held constant between samples (zero-order
    hold, like a sampled sensor).  All zeros (the default) is no noise."""

    x: float = 0.0
    y: float = 0.0
    phi: float = 0.0
    theta: float = 0.0
    v: float = 0.0
    omega: float = 0.0
    theta_dot: float = 0.0
    seed: int = 0
    """Seed of the noise stream (a seeded run is reproducible bit for bit)."""
    rate_hz: float = 100.0
    """Sample rate of the noise, Hz; with rk 1/rate_hz must be a multiple of rk_step, with
    cvodes a multiple or a divisor of dt_out; dopri5 (the default) and rk43 step onto every sample."""

    def __post_init__(self):
        for name in STATE_NAMES:
            object.__setattr__(self, name, validation.noise_std(f"noise.{name}", getattr(self, name)))
        object.__setattr__(self, "seed", validation.integer("noise.seed", self.seed, 0))
        object.__setattr__(self, "rate_hz", _positive("noise.rate_hz", self.rate_hz))

    @cached_property
    def std(self) -> tuple[float, ...]:
        """Standard deviations in STATE_NAMES order (once per frozen instance)."""
        return tuple(getattr(self, name) for name in STATE_NAMES)

    @cached_property
    def active(self) -> bool:
        """True if any standard deviation is positive."""
        return any(v > 0 for v in self.std)


@dataclass(frozen=True)
class Push:
    """A disturbance: at time ``t`` (s, on the output grid) the tilt rate theta_dot jumps by
    ``theta_dot`` (rad/s), as after a short push on the body."""

    t: float
    theta_dot: float

    def __post_init__(self):
        object.__setattr__(self, "t", _positive("push.t", self.t))
        object.__setattr__(self, "theta_dot", _finite("push.theta_dot", self.theta_dot))


def _on_grid(t, dt):
    n = t / dt
    return abs(n - round(n)) <= 1e-9 * max(1.0, n)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop scenario: the true ``vehicle`` (Params) and its model and actuation,
    the ``controller`` (with what it believes), the ``trajectory``, the ``initial``
    condition, the ``sim`` options, sensor ``noise``, an optional ``push`` and an optional
    ``montecarlo`` study.  Frozen and validated at construction; :meth:`paper` builds
    Section 6's, :func:`wipcas.io.config.load_scenario` reads one from TOML."""

    vehicle: Params
    vehicle_model: PlantVariant
    controller: Controller
    trajectory: Trajectory
    initial: Initial = field(default_factory=Initial)
    sim: SimOptions = field(default_factory=SimOptions)
    name: str = "scenario"
    actuation: Actuation = Actuation.WHEEL
    """The true vehicle's actuation (the controller's belief is controller.actuation)."""
    noise: Noise = field(default_factory=Noise)
    push: Push | None = None
    montecarlo: object | None = None
    """The [montecarlo] specification (only read by ``wipcas mc``)."""
    implementation: Implementation = Implementation.MODEL
    """``[controller] implementation``: ``model`` (the continuous loop) or ``firmware``
    (the generated C in the sampled-data loop, :mod:`wipcas.sim.sampled`)."""
    precision: Precision = Precision.SINGLE
    """``[controller] precision`` of the firmware (only with ``implementation = "firmware"``)."""
    sensors: Sensors | None = None
    """``[sensors]`` (issue 16): the controller is fed from the IMU and encoders through the
    ``estimator`` instead of the state (a sampled-data run, :mod:`wipcas.sim.sampled`)."""
    estimator: object | None = None
    """``[estimator]``: a kind's dataclass of :mod:`wipcas.control.estimator` (e.g.
    ``Complementary``); required with ``sensors``, refused without."""
    motors: MotorParams | None = None
    """``[motors]``: the TRUE DC motor of each wheel; the controller's torques pass through
    the inverse motor model to duties (a sampled-data run)."""
    controller_motors: MotorParams | None = None
    """``[controller.motors]``: the motor the controller's inverse model believes (None:
    the true ``motors``, like ``[controller.nominal]``)."""
    delay_samples: int = 0
    """``[motors] delay_samples``: 0, or 1 (the duty computed at sample k is applied at
    k + 1: a one-sample computation delay).  Only with ``motors``."""

    def __post_init__(self):
        object.__setattr__(self, "vehicle_model", PlantVariant.parse(self.vehicle_model, "vehicle.model"))
        object.__setattr__(self, "actuation", Actuation.parse(self.actuation, "vehicle.actuation"))
        object.__setattr__(self, "implementation",
                           Implementation.parse(self.implementation, "controller.implementation"))
        object.__setattr__(self, "precision", Precision.parse(self.precision, "controller.precision"))
        for name, cls in (("vehicle", Params), ("controller", Controller), ("trajectory", Trajectory),
                          ("initial", Initial), ("sim", SimOptions), ("noise", Noise)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"scenario.{name} = {getattr(self, name)!r}: expected a {cls.__name__}")
        if self.push is not None and not isinstance(self.push, Push):
            raise ValueError(f"scenario.push = {self.push!r}: expected a Push or None")
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"scenario.name = {self.name!r}: expected a non-empty str")
        sim = self.sim
        if self.push is not None:
            if self.push.t >= sim.t_end or not _on_grid(self.push.t, sim.dt_out):
                raise ValueError(f"push.t = {self.push.t}: must lie on the output grid "
                                 f"(a multiple of sim.dt_out = {sim.dt_out}) and before "
                                 f"sim.t_end = {sim.t_end}")
        if self.noise.active and sim.t_end * self.noise.rate_hz > 10 * MAX_OUTPUT_POINTS:
            raise ValueError(f"noise.rate_hz = {self.noise.rate_hz:g}: {sim.t_end:g} s of noise "
                             f"would need more than {10 * MAX_OUTPUT_POINTS:,} samples")
        if self.noise.active and sim.integrator is IntegratorKind.RK:
            period = 1.0 / self.noise.rate_hz
            if period < sim.rk_step * (1 - 1e-9) or not _on_grid(period, sim.rk_step):
                raise ValueError(f"noise.rate_hz = {self.noise.rate_hz}: its period 1/rate_hz "
                                 f"must be a multiple of sim.rk_step = {sim.rk_step} s (the noise "
                                 "is held over whole integrator steps)")
        if self.noise.active and sim.integrator is IntegratorKind.CVODES:
            period = 1.0 / self.noise.rate_hz
            if not (_on_grid(period, sim.dt_out) or _on_grid(sim.dt_out, period)):
                raise ValueError(f"noise.rate_hz = {self.noise.rate_hz}: with sim.integrator = "
                                 f"'cvodes' its period 1/rate_hz must be a multiple or a divisor "
                                 f"of sim.dt_out = {sim.dt_out} s")
        self._check_sensor_sections()
        if self.implementation.is_firmware or self.sampled:
            self._check_firmware()

    @property
    def sampled(self) -> bool:
        """True if the run is a sampled-data run (firmware, ``[sensors]`` or ``[motors]``)."""
        return (self.implementation.is_firmware or self.sensors is not None
                or self.motors is not None)

    @property
    def believed_motors(self) -> MotorParams | None:
        """The motor of the controller's inverse model: ``controller_motors`` or ``motors``."""
        return self.motors if self.controller_motors is None else self.controller_motors

    def _check_sensor_sections(self):
        """[sensors], [estimator], [motors] (issue 16)."""
        if self.sensors is not None and not isinstance(self.sensors, Sensors):
            raise ValueError(f"scenario.sensors = {_short(self.sensors)}: expected a Sensors or None")
        for name in ("motors", "controller_motors"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, MotorParams):
                raise ValueError(f"scenario.{name} = {_short(v)}: expected a MotorParams or None")
        if self.sensors is not None and self.estimator is None:
            raise ValueError("[estimator]: required with [sensors] (the controller is fed "
                             f"the estimate); kind is one of {[k.value for k in EstimatorKind]}")
        if self.sensors is None and self.estimator is not None:
            raise ValueError("[estimator]: not allowed without [sensors] (nothing to estimate "
                             "from; the controller is fed the state)")
        if self.estimator is not None:
            kind = getattr(self.estimator, "kind", None)
            if not isinstance(kind, EstimatorKind) or not hasattr(self.estimator, "param_vector"):
                raise ValueError(f"scenario.estimator = {_short(self.estimator)}: expected an "
                                 "estimator kind's dataclass (wipcas.control.estimator)")
        if self.controller_motors is not None and self.motors is None:
            raise ValueError("[controller.motors]: not allowed without [motors]")
        if isinstance(self.delay_samples, bool) or self.delay_samples not in (0, 1):
            raise ValueError(f"motors.delay_samples = {_short(self.delay_samples)}: must be 0 or 1")
        if self.delay_samples and self.motors is None:
            raise ValueError("motors.delay_samples = 1: only with [motors]")
        if self.sensors is not None:
            for name in ("imu_rate_hz", "encoder_rate_hz"):
                rate = getattr(self.sensors, name)
                if not _on_grid(1.0 / rate, FIRMWARE_DT):
                    raise ValueError(f"sensors.{name} = {rate:g}: its period must be a whole "
                                     f"multiple of the {FIRMWARE_DT * 1e3:g} ms loop sample "
                                     "(e.g. 1000, 500, 200 Hz)")
            if self.noise.active:
                raise ValueError("[noise]: not allowed with [sensors] (the sensors' own noise "
                                 "is in [sensors]; [noise] perturbs an exactly measured state)")
            try:
                self.estimator_params()
            except ValueError as err:
                raise ValueError(str(err)) from None

    def estimator_params(self, dt: float = FIRMWARE_DT) -> list[float]:
        """The estimator's parameter vector q at the sample period ``dt`` (s; the loop's
        FIRMWARE_DT unless a firmware configuration says otherwise): a kind may take the
        whole scenario (``param_vector_for(scenario, dt)``), else ``param_vector(dt, cpr,
        r, d)`` with the controller's nominal r and d."""
        est = self.estimator
        if hasattr(est, "param_vector_for"):
            return list(est.param_vector_for(self, dt))
        nom = self.controller.nominal
        return list(est.param_vector(dt, self.sensors.encoder_cpr, nom.r, nom.d))

    def _check_firmware(self):
        """What the sampled-data firmware loop needs (wipcas.sim.sampled)."""
        why = (f"controller.implementation = {self.implementation.value!r}"
               if self.implementation.is_firmware else
               "[sensors]/[motors] (a sampled-data run)")
        if self.controller.family.firmware is None:
            raise ValueError(f"{why}: controller.variant = "
                             f"{self.controller.variant!r} declares no firmware support; only "
                             "the corrected controller is generated as firmware")
        if self.vehicle_model is not PlantVariant.DERIVED:
            raise ValueError(f"{why}: vehicle.model = "
                             f"{self.vehicle_model.value!r}; the firmware loop's plant step is "
                             "generated from the derived model only")
        dt = FIRMWARE_DT
        if not _on_grid(self.sim.dt_out, dt):
            raise ValueError(f"sim.dt_out = {self.sim.dt_out}: with {why}"
                             f" it must be a multiple of the sample time {dt:g} s")
        if self.noise.active and not _on_grid(1.0 / self.noise.rate_hz, dt):
            raise ValueError(f"noise.rate_hz = {self.noise.rate_hz}: with {why}"
                             f" its period must be a multiple of {dt:g} s")

    @classmethod
    def paper(cls, variant="corrected", gains=None, **changes) -> "Scenario":
        """Section 6: paper vehicle, circle R = 2 m.  omega_d is not given in the paper;
        0.5 rad/s is used.  The printed variant also uses the printed reference, and cvodes.

        ``changes`` replace fields.  With ``vehicle=my`` and no ``controller``, the
        controller's nominal parameters and believed actuation follow ``my`` and ``actuation``
        (a mismatch must be asked for by passing a controller).  ``actuation`` (``"wheel"`` or
        ``"body"``) is required for a vehicle other than the paper's.

        ``gains``: None (Section 6's, allowed only for the paper's own vehicle), a gains
        object of the variant, ``"defaults"`` (Section 6's on any vehicle, explicitly) or
        ``"tune"`` (designed for the vehicle by :func:`wipcas.design.tune.design_for`, as
        ``wipcas tune`` does; the name then ends in ``_tuned``).  Like a scenario file, a
        vehicle other than the paper's with no gains is an error: Section 6's gains do not
        carry over (they fall on the three example vehicles of scenarios/vehicles/)."""
        family = registry.get(variant, "controller.variant")
        variant = family.name
        p = changes.get("vehicle", Params.paper())
        if not isinstance(p, Params):
            raise TypeError(f"Scenario.paper(vehicle={p!r}): expected a Params "
                            f"(got {type(p).__name__})")
        if gains is None and "controller" not in changes and p != Params.paper():
            raise ValueError(
                "Scenario.paper(vehicle=...): the vehicle is not the paper's and no gains are "
                "given; the Section 6 gains are designed for the paper's vehicle and do not "
                "carry over. Pass gains=\"tune\" to design gains for it (as `wipcas tune` does), "
                "gains=<a gains object>, or gains=\"defaults\" to use the Section 6 gains anyway")
        explicit = None if isinstance(gains, str) or gains is None else gains
        if isinstance(gains, str) and gains not in ("defaults", "tune"):
            raise ValueError(f"Scenario.paper(gains={gains!r}): must be None, a gains object, "
                             "\"defaults\" or \"tune\"")
        if "actuation" not in changes and p != Params.paper():
            raise ValueError(
                "Scenario.paper(vehicle=...): the vehicle is not the paper's and actuation is not "
                "given; pass actuation=\"wheel\" (the paper's B-bar, no motor reaction on the "
                "body) or actuation=\"body\" (motors' stators on the chassis, as on any "
                "self-propelled robot)")
        if p != Params.paper():            # issue 20, B3: the unit slips of a vehicle of one's own
            import warnings
            from wipcas.model import plausibility
            plausibility.check_units(p, "Scenario.paper(vehicle=...)")
            for msg in plausibility.check_plausible(p):
                warnings.warn(f"Scenario.paper(vehicle=...): {msg}",
                              plausibility.PlausibilityWarning, stacklevel=2)
        actuation = Actuation.parse(changes.get("actuation", Actuation.WHEEL), "actuation")
        # the controller believes the scenario's actuation; a mismatch is asked for by passing
        # a controller (issue 20, B1)
        # the family's paper reference (printed: the printed one) and integrator (printed:
        # cvodes, ``wipcas.control.laws.adaptive_fuzzy``)
        traj = make_trajectory(family.paper_trajectory, radius=2.0, omega=0.5)
        base = dict(vehicle=p, vehicle_model=PlantVariant.DERIVED,
                    controller=Controller.build(variant, p, explicit, actuation=actuation),
                    trajectory=traj, name=f"paper_{variant}")
        if family.paper_integrator is not None:
            base["sim"] = SimOptions(integrator=IntegratorKind.parse(family.paper_integrator,
                                                                     "paper_integrator"))
        base.update(changes)
        sc = cls(**base)
        if gains == "tune":
            from wipcas.design import tune          # tune builds on scenarios; imported only when asked
            sc = tune.tuned_scenario(sc, tune.design_for(sc, variant=variant).gains, variant)
            sc = replace(sc, name=f"{sc.name}_tuned")
        return sc
