"""Monte Carlo sampling: run i's values are a pure function of (seed, i).

Run i draws from its own generator, ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(i,)))`` (the i-th child of ``SeedSequence(seed).spawn``), so a chunk of
runs computed on any worker, in any order, gives the same values as the whole batch
on one machine.  In that generator, the varied quantities are drawn in the order of
:attr:`MonteCarloSpec.names` (vehicle parameters in PARAM_NAMES order, then initial
state fields), then the run's noise seed (also the run's ``[sensors] seed``).  The distributions are described in
:mod:`wipcas.studies.spec`.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from wipcas.studies.spec import Distribution, MonteCarloSpec
from wipcas.model.params import PARAM_NAMES
from wipcas.sim.scenario import Scenario

#: Truncation of the normal distribution, in sigmas (the interval's half-width is 2 sigma).
NORMAL_TRUNCATION = 2.0
NOISE_SEED_BOUND = 2**31 - 1


@dataclass(frozen=True)
class RunPoint:
    """One run of a batch: its index, the values of the varied quantities and its noise seed."""

    index: int
    values: tuple[tuple[str, float], ...]
    noise_seed: int | None = None

    def as_dict(self) -> dict:
        """The varied values as {name: value}."""
        return dict(self.values)


def run_rng(seed: int, index: int) -> np.random.Generator:
    """Run ``index``'s generator: the index-th child of SeedSequence(seed)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def intervals(spec: MonteCarloSpec, base: Scenario) -> dict[str, tuple[float, float]]:
    """name -> (lo, hi) of every varied quantity: nominal x (1 +- w), or the initial range."""
    out = {}
    for k, w in spec.vary:
        if isinstance(w, tuple):
            out[k] = w
            continue
        nom = _nominal(base, k)
        lo, hi = nom * (1.0 - w), nom * (1.0 + w)
        out[k] = (min(lo, hi), max(lo, hi))
    out.update(dict(spec.initial))
    return out


_COMPONENTS = {"x": 0, "y": 1, "z": 2}


def _split(name: str):
    """'motors.R' -> ('motors', 'R', None); 'sensors.gyro_bias_y' -> ('sensors', 'gyro_bias', 1)."""
    sec, field_ = name.split(".", 1)
    for vec in ("gyro_bias", "accel_bias"):
        if field_.startswith(vec + "_"):
            return sec, vec, _COMPONENTS[field_[-1]]
    return sec, field_, None


def _nominal(base: Scenario, name: str) -> float:
    """The base scenario's value of a varied quantity (vehicle, motors.*, sensors.*)."""
    if "." not in name:
        return getattr(base.vehicle, name)
    sec, field_, i = _split(name)
    v = getattr(getattr(base, sec), field_)
    return v if i is None else v[i]


def _draw(rng: np.random.Generator, dist: Distribution, lo: float, hi: float) -> float:
    if dist is Distribution.UNIFORM:
        return float(rng.uniform(lo, hi))
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    while True:  # truncated normal by rejection (accepts 95.4 % of the draws)
        z = rng.standard_normal()
        if abs(z) <= NORMAL_TRUNCATION:
            return float(mid + half * z / NORMAL_TRUNCATION)


def sample_point(spec: MonteCarloSpec, base: Scenario, index: int) -> RunPoint:
    """The values of run ``index`` (0 <= index < spec.n): a pure function of (spec.seed, index)."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < spec.n:
        raise ValueError(f"run index = {index!r}: must be an integer with 0 <= index < n = {spec.n}")
    rng = run_rng(spec.seed, int(index))
    iv = intervals(spec, base)
    values = tuple((k, _draw(rng, spec.distribution, *iv[k])) for k in spec.names)
    noise_seed = int(rng.integers(0, NOISE_SEED_BOUND))
    return RunPoint(int(index), values, noise_seed)


def sample_points(spec: MonteCarloSpec, base: Scenario, indices=None) -> list[RunPoint]:
    """The run points of ``indices`` (default: all ``spec.n``), each drawn by
    :func:`sample_point` from its own generator."""
    return [sample_point(spec, base, i) for i in (range(spec.n) if indices is None else indices)]


def apply_point(base: Scenario, point: RunPoint, torque_limit: float | None = None,
                noise=None) -> Scenario:
    """The plain scenario of one run: ``base`` with the point's vehicle parameters and
    initial state, the torque limit and sensor noise (if given; else the base's own), the
    point's noise seed (when there is noise) and no [montecarlo].  The controller keeps its
    nominal parameters."""
    vals = point.as_dict()
    changes: dict = {}
    veh = {k: v for k, v in vals.items() if k in PARAM_NAMES}
    if veh:
        changes["vehicle"] = replace(base.vehicle, **veh)
    for sec in ("motors", "sensors"):          # issue 16: the TRUE motors, the sensors
        obj = getattr(base, sec)
        mine = {k: v for k, v in vals.items() if k.startswith(sec + ".")}
        upd: dict = {}
        for k, v in mine.items():
            _, field_, i = _split(k)
            if i is None:
                upd[field_] = v
            else:
                vec = list(upd.get(field_, getattr(obj, field_)))
                vec[i] = v
                upd[field_] = tuple(vec)
        if sec == "sensors" and obj is not None and point.noise_seed is not None:
            upd["seed"] = point.noise_seed        # each run's sensor seed, as [noise] seed
        if upd:
            changes[sec] = replace(obj, **upd)
            if sec == "motors" and base.controller_motors is None:
                changes["controller_motors"] = base.motors   # the inverse model keeps its own
    ini = {k: v for k, v in vals.items() if k not in PARAM_NAMES and "." not in k}
    if ini:
        changes["initial"] = replace(base.initial, **ini)
    if torque_limit is not None:
        changes["controller"] = replace(base.controller, torque_limit=torque_limit)
    noise = base.noise if noise is None else noise
    if noise.active and point.noise_seed is not None:
        noise = replace(noise, seed=point.noise_seed)
    if noise != base.noise:
        changes["noise"] = noise
    if base.montecarlo is not None:
        changes["montecarlo"] = None
    return replace(base, **changes)
