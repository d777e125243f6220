"""The ``[montecarlo]`` section of a scenario file: what ``wipcas mc`` varies, and how.

    [montecarlo]
    n = 1000                                  # runs (default 100; --n overrides)
    seed = 0                                  # master seed (default 0; --seed overrides)
    distribution = "uniform"                  # "uniform" (default) | "normal"
    vary = { m_p = 0.2, l = 0.2, J_c = 0.2 }  # relative half-widths w of the TRUE vehicle
    # and of the TRUE motors / the sensors (issue 16): w, or an absolute range [lo, hi]
    # vary = { m_p = 0.2, motors = { R = 0.2, k_t = 0.2 }, sensors = { gyro_bias_y = [-0.01, 0.01] } }
    initial = { theta = [-0.3, 0.3] }         # [lo, hi] ranges of Initial fields
    sensor_noise = { theta = 0.002, theta_dot = 0.01, rate_hz = 100.0 }   # as [noise], no seed
    torque_limit = 30.0                       # N*m per wheel, as [controller] torque_limit

Every varied quantity has an interval: nominal x (1 - w, 1 + w) for ``vary`` (the
nominal is the ``[vehicle]`` value; the controller keeps its own nominal), [lo, hi]
for ``initial`` and for a ``vary`` entry given as a range.  ``vary`` also addresses
``motors.<field>`` (a numeric MotorParams field of the true ``[motors]``; the
controller's inverse model keeps its own) and ``sensors.<field>`` (a numeric
``[sensors]`` field, or one bias component ``gyro_bias_x``..``accel_bias_z``); in a
TOML inline table these are nested tables (``motors = { R = 0.2 }``) or dotted keys
(``motors.R = 0.2``).  A run's sensor seed is drawn per run, like its noise seed.  ``uniform`` draws uniformly on it; ``normal`` draws from a normal
distribution centred on the interval with sigma = half-width / 2 (so w = 2 sigma),
truncated to the interval (redrawn until inside), so that both distributions have
the same support and a physical parameter stays positive.  The sampling rule is in
:mod:`wipcas.studies.sampling`.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

from wipcas.base.options import Option
from wipcas.base import validation
from wipcas.base.validation import show_value
from wipcas.model.motors import MOTOR_PARAM_NAMES
from wipcas.model.params import PARAM_NAMES
from wipcas.model.sensors import SENSOR_FIELDS
from wipcas.sim.scenario import Initial, Noise

#: the sensors.* quantities vary may address (scalars, then the bias components)
SENSOR_VARY = tuple(n for n in SENSOR_FIELDS if n not in (
    "gyro_bias", "accel_bias", "encoder_cpr", "seed", "imu_rate_hz", "encoder_rate_hz")) + tuple(
    f"{b}_{c}" for b in ("gyro_bias", "accel_bias") for c in "xyz")
#: every name vary may address, in draw order
VARY_NAMES = (PARAM_NAMES + tuple(f"motors.{n}" for n in MOTOR_PARAM_NAMES)
              + tuple(f"sensors.{n}" for n in SENSOR_VARY))

KEYS = ("n", "seed", "distribution", "vary", "initial", "sensor_noise", "torque_limit")
INITIAL_NAMES = tuple(f.name for f in fields(Initial))
DEFAULT_N = 100
DEFAULT_SEED = 0
MAX_SEED = 2**63 - 1
#: At most this many runs in one study (issue 10: bound what a configuration can demand).
MAX_RUNS = 1_000_000


class Distribution(Option):
    """How ``wipcas mc`` draws a varied quantity on its interval: ``uniform`` or ``normal``
    (truncated to the interval, sigma = half-width / 2)."""
    UNIFORM = "uniform"   # uniform on the interval
    NORMAL = "normal"     # N(centre, (half-width/2)^2), truncated to the interval


@dataclass(frozen=True)
class MonteCarloSpec:
    """What a Monte Carlo study varies.  Frozen and hashable (tuples of pairs)."""

    n: int = DEFAULT_N
    """Number of runs."""
    seed: int = DEFAULT_SEED
    """Master seed, 0 <= seed < 2**63; run i's draws depend on (seed, i) only."""
    distribution: Distribution = Distribution.UNIFORM
    vary: tuple[tuple[str, object], ...] = ()
    """(name, relative half-width w with 0 < w < 1, or an absolute range (lo, hi)), in
    VARY_NAMES order: Params fields, ``motors.<field>``, ``sensors.<field>``."""
    initial: tuple[tuple[str, tuple[float, float]], ...] = ()
    """(Initial field, (lo, hi)), lo <= hi, in Initial field order; theta within (-pi/2, pi/2)."""
    sensor_noise: Noise | None = None
    """A :class:`wipcas.sim.scenario.Noise` for every run (its seed is drawn per run), or None:
    then the scenario's own ``[noise]`` is used, with a seed drawn per run."""
    torque_limit: float | None = None
    """N*m per wheel for every run, or None: the scenario's ``[controller] torque_limit``."""

    def __post_init__(self):
        _int("montecarlo.n", self.n, 1, MAX_RUNS)
        _int("montecarlo.seed", self.seed, 0, MAX_SEED)
        object.__setattr__(self, "distribution",
                           Distribution.parse(self.distribution, "montecarlo.distribution"))
        vary = dict(self.vary)
        for k, w in vary.items():
            if k not in VARY_NAMES:
                raise ValueError(f"montecarlo.vary.{k}: unknown parameter; allowed: {list(VARY_NAMES)}")
            if isinstance(w, (tuple, list)):
                if problem := range_problem(k, w):
                    raise ValueError(f"montecarlo.vary.{k} = {show_value(w)}: {problem}")
                vary[k] = (float(w[0]), float(w[1]))
            elif problem := width_problem(w):
                raise ValueError(f"montecarlo.vary.{k} = {show_value(w)}: {problem}")
            else:
                vary[k] = float(w)
        object.__setattr__(self, "vary", tuple((k, vary[k]) for k in VARY_NAMES if k in vary))
        ini = dict(self.initial)
        for k, rng in ini.items():
            if k not in INITIAL_NAMES:
                raise ValueError(f"montecarlo.initial.{k}: unknown initial-state field; "
                                 f"allowed: {list(INITIAL_NAMES)}")
            if problem := range_problem(k, rng):
                raise ValueError(f"montecarlo.initial.{k} = {show_value(rng)}: {problem}")
        object.__setattr__(self, "initial", tuple((k, (float(ini[k][0]), float(ini[k][1])))
                                                  for k in INITIAL_NAMES if k in ini))
        if self.sensor_noise is not None and not isinstance(self.sensor_noise, Noise):
            raise ValueError(f"montecarlo.sensor_noise = {self.sensor_noise!r}: expected a Noise or None")
        if self.torque_limit is not None:
            object.__setattr__(self, "torque_limit", validation.positive(
                "montecarlo.torque_limit", self.torque_limit,
                "must be a finite number > 0 (N*m per wheel)"))

    @property
    def names(self) -> tuple[str, ...]:
        """The varied quantities, in draw order (vehicle parameters, then initial state)."""
        return tuple(k for k, _ in self.vary) + tuple(k for k, _ in self.initial)

    def check_with(self, scenario) -> None:
        """ValueError if the study-wide sensor noise cannot run with ``scenario`` (its
        rate against the rk step; the message names ``[montecarlo].sensor_noise``), or if
        ``vary`` names motors.* / sensors.* without [motors] / [sensors]."""
        for k, _ in self.vary:
            sec = k.split(".", 1)[0] if "." in k else None
            if sec is not None and getattr(scenario, sec) is None:
                raise ValueError(f"[montecarlo].vary.{k}: the scenario has no [{sec}] section")
        if self.sensor_noise is None:
            return
        try:
            replace(scenario, noise=self.sensor_noise, montecarlo=None)
        except ValueError as err:
            raise ValueError(str(err).replace("noise.", "[montecarlo].sensor_noise.", 1)) from None

    def with_run_count(self, n: int | None = None, seed: int | None = None) -> "MonteCarloSpec":
        """The spec with ``n`` and/or ``seed`` replaced (command-line overrides)."""
        return replace(self, n=self.n if n is None else n, seed=self.seed if seed is None else seed)


def width_problem(w) -> str | None:
    """What is wrong with a relative half-width of ``vary`` (None: nothing)."""
    if _bad_number(w) or not 0 < w < 1:
        return ("must be a relative half-width w with 0 < w < 1 (the true value is drawn "
                "from nominal x (1 +- w))")
    return None


def range_problem(name: str, rng) -> str | None:
    """What is wrong with an ``initial`` range of field ``name`` (None: nothing)."""
    if not isinstance(rng, (tuple, list)) or len(rng) != 2 or any(map(_bad_number, rng)):
        return "must be a range [lo, hi] of two finite numbers"
    if rng[0] > rng[1]:
        return "must be a range [lo, hi] with lo <= hi"
    if name == "theta" and not (validation.is_upright(rng[0]) and validation.is_upright(rng[1])):
        return "must lie within (-pi/2, pi/2) (upright)"
    return None


def _bad_number(x) -> bool:
    return not validation.is_real(x) or validation.finite_float(x) is None


def _int(where, value, lo, hi):
    validation.integer(where, value, lo, hi)


def montecarlo_to_dict(spec: MonteCarloSpec) -> dict:
    """The spec as a TOML-shaped ``[montecarlo]`` table (``parse_montecarlo`` reads it back)."""
    out = {"n": spec.n, "seed": spec.seed, "distribution": spec.distribution.value}
    if spec.torque_limit is not None:
        out["torque_limit"] = spec.torque_limit
    if spec.vary:
        vary: dict = {}
        for k, w in spec.vary:
            val = list(w) if isinstance(w, tuple) else w
            if "." in k:
                sec, name = k.split(".", 1)
                vary.setdefault(sec, {})[name] = val
            else:
                vary[k] = val
        out["vary"] = vary
    if spec.initial:
        out["initial"] = {k: list(v) for k, v in spec.initial}
    if spec.sensor_noise is not None:
        out["sensor_noise"] = {f.name: getattr(spec.sensor_noise, f.name)
                               for f in fields(Noise) if f.name != "seed"}
    return out


def parse_montecarlo(cx, table, noise_parser) -> MonteCarloSpec:
    """Validate the ``[montecarlo]`` table of a scenario file.  ``cx`` is the config
    checker (``wipcas.io.config._Ctx``: errors name the file, key, value and what is allowed);
    ``noise_parser(section, table)`` parses a ``[noise]``-shaped table."""
    t = cx.table("[montecarlo]", table)
    cx.known("[montecarlo]", t, KEYS)
    kw = {}
    for k in ("n", "seed"):
        if k in t:
            kw[k] = cx.integer(f"[montecarlo].{k}", t[k], minimum=1 if k == "n" else 0)
    if "seed" in kw and kw["seed"] > MAX_SEED:
        raise cx.fail("[montecarlo].seed", t["seed"], f"must be an integer >= 0 and <= {MAX_SEED}")
    if "distribution" in t:
        kw["distribution"] = cx.choice("[montecarlo].distribution", t["distribution"],
                                       tuple(d.value for d in Distribution))
    if "vary" in t:
        vary = dict(cx.table("[montecarlo].vary", t["vary"]))
        subs = {"motors": MOTOR_PARAM_NAMES, "sensors": SENSOR_VARY}
        for sec, allowed in subs.items():        # nested tables / dotted keys
            if sec in vary:
                sub = cx.table(f"[montecarlo].vary.{sec}", vary.pop(sec))
                cx.known(f"[montecarlo].vary.{sec}", sub, allowed)
                vary.update({f"{sec}.{k}": v for k, v in sub.items()})
        cx.known("[montecarlo].vary", vary, VARY_NAMES)
        out = {}
        for k, w in vary.items():
            key = f"[montecarlo].vary.{k}"
            if isinstance(w, list):
                if len(w) != 2:
                    raise cx.fail(key, w, "must be a relative half-width w (0 < w < 1) or a "
                                  "range [lo, hi] of two numbers")
                out[k] = tuple(cx.number(key, v, "finite") for v in w)
                if problem := range_problem(k, out[k]):
                    raise cx.fail(key, w, problem)
                continue
            out[k] = cx.number(key, w)
            if problem := width_problem(out[k]):
                raise cx.fail(key, w, problem)
        kw["vary"] = tuple(out.items())
    if "initial" in t:
        ini = cx.table("[montecarlo].initial", t["initial"])
        cx.known("[montecarlo].initial", ini, INITIAL_NAMES)
        out = {}
        for k, rng in ini.items():
            key = f"[montecarlo].initial.{k}"
            if not isinstance(rng, list) or len(rng) != 2:
                raise cx.fail(key, rng, "must be a range [lo, hi] of two numbers")
            out[k] = tuple(cx.number(key, v, "finite") for v in rng)
            if problem := range_problem(k, out[k]):
                raise cx.fail(key, rng, problem)
        kw["initial"] = tuple(out.items())
    if "sensor_noise" in t:
        noise = cx.table("[montecarlo].sensor_noise", t["sensor_noise"])
        if "seed" in noise:
            raise cx.fail("[montecarlo].sensor_noise.seed", noise["seed"],
                          "not allowed here: each run's noise seed is drawn from the Monte Carlo "
                          "seed (see `wipcas mc --export-run` for one run's seed)")
        kw["sensor_noise"] = noise_parser("[montecarlo].sensor_noise", noise)
    if "torque_limit" in t:
        kw["torque_limit"] = cx.number("[montecarlo].torque_limit", t["torque_limit"])
    return MonteCarloSpec(**kw)
