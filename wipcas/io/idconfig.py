"""The ``[identify]`` and ``[experiment]`` sections of a scenario file (issue 19).

    [identify]                        # read by `wipcas identify` only
    free = ["l", "J_c", "J_phi"]      # parameters to fit (the rest of [vehicle] is measured)
    guess = { l = 0.9 }               # initial guesses (default: the [vehicle] values)
    segment_s = 1.0                   # shooting segment, s (default 1.0)
    substeps = 2                      # RK4 steps per log sample interval (default 2)
    max_iter = 100                    # IPOPT iterations per fit (default 100)
    imu_height = 0.3                  # m, IMU above the axle (logs with gyro_* / accel_*)
    encoder_cpr = 4096                # counts per wheel revolution (logs with enc_l / enc_r)
    [identify.motors]                 # the DC motors (logs with duty_l / duty_r):
    R = 1.2                           #   every MotorParams field but L (wipcas.model.motors)
    ...

    [experiment]                      # written by `wipcas experiment`; every field explicit
    duration_s = 30.0                 # ... the fields of wipcas.analysis.experiment.ExperimentSpec
    noise = { theta = 0.002 }         # the simulated log's measurement noise (std, SI units)
    seed = 0                          # its seed
    columns = ["theta", "theta_dot", "v", "omega"]   # the states the simulated log has

Errors are one line naming the file, the key, the value and what is allowed (exit 2).
"""
from __future__ import annotations

from dataclasses import fields

from wipcas.analysis.experiment import ExperimentSpec
from wipcas.analysis.identify import BIAS_NAMES, FREE_MOTOR_NAMES, IdentifySpec
from wipcas.io.config import ConfigError, _Ctx, load_toml
from wipcas.model.exported import STATE_NAMES
from wipcas.model.motors import MotorParams
from wipcas.model.params import PARAM_NAMES

IDENTIFY_KEYS = ("free", "guess", "segment_s", "substeps", "max_iter", "imu_height",
                 "encoder_cpr", "motors")
MOTOR_KEYS = tuple(f.name for f in fields(MotorParams))
EXPERIMENT_FIELDS = tuple(f.name for f in fields(ExperimentSpec))
EXPERIMENT_KEYS = EXPERIMENT_FIELDS + ("noise", "seed", "columns")


def identify_spec(path, scenario) -> IdentifySpec:
    """The ``[identify]`` section of the file ``path`` (required) for ``scenario`` (its
    [vehicle] is the guess where [identify] guess gives none)."""
    path, data = load_toml(path)
    cx = _Ctx(str(path))
    if "identify" not in data:
        raise ConfigError(f"{path}: [identify]: the section is required by `wipcas identify` "
                          '(e.g. [identify] free = ["l", "J_c", "J_phi"])')
    t = cx.table("[identify]", data["identify"])
    cx.known("[identify]", t, IDENTIFY_KEYS)
    free = t.get("free")
    allowed = PARAM_NAMES + BIAS_NAMES + (FREE_MOTOR_NAMES if "motors" in t else ())
    if (not isinstance(free, list) or not free or any(k not in allowed for k in free)
            or len(set(free)) != len(free)):
        raise cx.fail("[identify].free", "(missing)" if free is None else free,
                      f"must be a non-empty list of distinct parameter names from {list(PARAM_NAMES)}"
                      f", gyro biases {list(BIAS_NAMES)} (or motor constants "
                      f"{list(FREE_MOTOR_NAMES)} with [identify.motors])")
    guess = cx.table("[identify].guess", t.get("guess", {}))
    cx.known("[identify].guess", guess, PARAM_NAMES)
    for k in guess:
        if k not in free:
            raise cx.fail(f"[identify].guess.{k}", guess[k], f"is not free; free = {free} (a "
                          "measured value belongs in [vehicle])")
    values = {k: cx.number(f"[identify].guess.{k}", v) for k, v in guess.items()}
    kw = {}
    if "segment_s" in t:
        kw["segment_s"] = cx.number("[identify].segment_s", t["segment_s"])
    for k in ("substeps", "max_iter"):
        if k in t:
            kw[k] = cx.integer(f"[identify].{k}", t[k], minimum=1, maximum=10_000)
    if "imu_height" in t:
        kw["imu_height"] = cx.number("[identify].imu_height", t["imu_height"], "finite")
    if "encoder_cpr" in t:
        kw["encoder_cpr"] = cx.number("[identify].encoder_cpr", t["encoder_cpr"], "positive")
    if "motors" in t:
        m = cx.table("[identify.motors]", t["motors"])
        cx.known("[identify.motors]", m, MOTOR_KEYS)
        missing = [k for k in MOTOR_KEYS if k != "L" and k not in m]
        if missing:
            raise cx.fail(f"[identify.motors].{missing[0]}", "(missing)",
                          f"required: [identify.motors] gives every field of "
                          f"{[k for k in MOTOR_KEYS if k != 'L']}")
        if m.get("L"):
            raise cx.fail("[identify.motors].L", m["L"],
                          "not allowed: the identification's motor model is quasi-static "
                          "(no electrical lag); a lag of L/R well below the log's sample "
                          "period does not matter to the fit; remove L")
        try:
            kw["motors"] = MotorParams(**{k: cx.number(f"[identify.motors].{k}", v, "nonnegative")
                                          for k, v in m.items()})
        except ValueError as err:
            raise ConfigError(f"{path}: [identify.motors].{str(err).removeprefix('motors.')}") \
                from None
    try:
        return IdentifySpec(guess=scenario.vehicle.replace(**values), free=tuple(free),
                            variant=scenario.vehicle_model, actuation=scenario.actuation, **kw)
    except ValueError as err:
        raise ConfigError(f"{path}: {err}") from None


def experiment_section(path) -> tuple[ExperimentSpec, dict, int, tuple] | None:
    """(spec, noise, seed, columns) of the ``[experiment]`` section of ``path``, or None."""
    path, data = load_toml(path)
    if "experiment" not in data:
        return None
    cx = _Ctx(str(path))
    t = cx.table("[experiment]", data["experiment"])
    cx.known("[experiment]", t, EXPERIMENT_KEYS)
    missing = [k for k in EXPERIMENT_FIELDS if k not in t]
    if missing:
        raise cx.fail(f"[experiment].{missing[0]}", "(missing)",
                      f"required: [experiment] gives every field {list(EXPERIMENT_FIELDS)}")
    kw = {}
    for k in EXPERIMENT_FIELDS:
        if k in ("n_freq", "substeps"):
            kw[k] = cx.integer(f"[experiment].{k}", t[k], minimum=1, maximum=1000)
        else:
            kw[k] = cx.number(f"[experiment].{k}", t[k], "nonnegative")
    try:
        spec = ExperimentSpec(**kw)
    except ValueError as err:
        raise ConfigError(f"{path}: {err}") from None
    noise = cx.table("[experiment].noise", t.get("noise", {}))
    cx.known("[experiment].noise", noise, STATE_NAMES)
    noise = {k: cx.number(f"[experiment].noise.{k}", v, "nonnegative") for k, v in noise.items()}
    seed = cx.integer("[experiment].seed", t.get("seed", 0), minimum=0)
    cols = t.get("columns", list(STATE_NAMES))
    if (not isinstance(cols, list) or any(c not in STATE_NAMES for c in cols) or "theta" not in cols
            or not ({"v", "theta_dot"} & set(cols))):
        raise cx.fail("[experiment].columns", cols, f"must be a list of state names from "
                      f"{list(STATE_NAMES)} including theta and one of v, theta_dot")
    return spec, noise, seed, tuple(c for c in STATE_NAMES if c in cols)


def experiment_toml(spec: ExperimentSpec, noise: dict, seed: int, columns) -> str:
    """The ``[experiment]`` section as TOML text."""
    from wipcas.io.config import _toml_value
    lines = ["", "[experiment]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in spec.as_dict().items()]
    lines.append("noise = { " + ", ".join(f"{k} = {_toml_value(float(v))}" for k, v in noise.items())
                 + " }")
    lines.append(f"seed = {seed}")
    lines.append(f"columns = {_toml_value(list(columns))}")
    return "\n".join(lines) + "\n"


def identified_scenario(scenario, result):
    """``scenario`` with the identified [vehicle] (the controller believes it too; its gains
    are kept: run ``wipcas tune`` next) and ``[montecarlo] vary`` from the intervals (the
    rest of an existing [montecarlo] kept)."""
    from dataclasses import replace

    from wipcas.studies.spec import MonteCarloSpec
    vary = tuple(result.vary().items())
    mc = scenario.montecarlo
    mc = MonteCarloSpec(vary=vary) if mc is None else replace(mc, vary=vary)
    ctrl = replace(scenario.controller, nominal=result.params)
    return replace(scenario, vehicle=result.params, controller=ctrl, montecarlo=mc)


def identified_toml(scenario, result, logs) -> str:
    """TOML of :func:`identified_scenario`, headed by what was identified and how well."""
    from wipcas.io.config import scenario_to_toml
    sc = identified_scenario(scenario, result)
    head = [f"# [vehicle] identified by `wipcas identify` from {', '.join(lg.source for lg in logs)}",
            f"# (free: {', '.join(result.spec.free)}; the other [vehicle] values as measured).",
            "# value, standard error and 95 % interval (Fisher information at the optimum, noise",
            "# variance from the residuals); [montecarlo] vary w = exp(1.96 sd) - 1 of each:"]
    for row in result.table():
        if row["reported"]:
            head.append(f"#   {row['name']} = {row['value']:.6g} +- {row['se']:.3g} "
                        f"(95 %: {row['lo']:.6g} .. {row['hi']:.6g})")
        else:
            head.append(f"#   {row['name']}: NOT IDENTIFIABLE from these logs; [vehicle] keeps the "
                        f"guess {row['value']:.6g} and [montecarlo] varies it by +-50 %")
    head.append("# [controller] gains are the input file's: run `wipcas tune` on this file.")
    return "\n".join(head) + "\n" + scenario_to_toml(sc)
