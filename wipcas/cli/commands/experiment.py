"""``wipcas experiment --config VEHICLE.toml --out EXP.toml [--log SIM.csv [--true TRUE.toml]]``.

Writes EXP.toml: an identification run for the real robot (:mod:`wipcas.analysis.experiment`):
the vehicle's controller re-tuned as the ``lqr`` variant, started at rest, with a multisine
added to the wheel torques; the ``[experiment]`` section gives the excitation (amplitudes
scaled down until the simulated tilt stays within ``tilt_limit`` on the nominal vehicle), the
log rate and the noise of a simulated log.  ``--log SIM.csv`` also writes the simulated log
(the log format of ``wipcas identify``) of the run on the ``[vehicle]`` of ``--true`` (default:
the config's own), so the loop experiment -> log -> identify can be rehearsed.  If the
config has an ``[experiment]`` section already, it is used as given.
"""
from __future__ import annotations

NAME = "experiment"
HELP = "design a safe excitation run for identification (and simulate its log)"
ORDER = 11

DEFAULT_NOISE = {"x": 0.001, "y": 0.001, "phi": 0.002, "theta": 0.002, "v": 0.01, "omega": 0.01,
                 "theta_dot": 0.01}


def add_arguments(p) -> None:
    """The options of ``wipcas experiment``: ``--config``, ``--out``, ``--log``, ``--true``,
    ``--duration`` and the rest of the experiment's settings."""
    p.add_argument("--config", required=True, help="scenario TOML of the vehicle (any gains)")
    p.add_argument("--out", required=True, help="experiment scenario TOML to write")
    p.add_argument("--log", default=None, help="also write the simulated log (CSV) of the run")
    p.add_argument("--true", default=None, metavar="TRUE.toml",
                   help="simulate the log on this file's [vehicle] (default: the config's)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="length of the run, s (default 30; ignored if the config has [experiment])")


def run(args) -> int:
    """Design the identification experiment for the scenario's vehicle, write it as a
    scenario file (and the simulated log with ``--log``); returns an exit code of
    :mod:`wipcas.cli.exitcodes`."""
    from wipcas.analysis import experiment as ex
    from wipcas.base.errors import UsageError
    from wipcas.cli.exitcodes import FELL
    from wipcas.design import tune
    from wipcas.io.config import load_scenario, scenario_to_toml
    from wipcas.io.idconfig import experiment_section, experiment_toml
    from wipcas.io.logs import log_text
    from wipcas.io.outdir import check_out_file, write_text_atomic

    check_out_file(args.out)
    if args.log is not None:
        check_out_file(args.log, "--log")
    elif args.true is not None:
        raise UsageError("--true: only with --log (it names the vehicle the log is simulated on)")
    if args.duration is not None and not (args.duration > 0 and args.duration < 1e6):
        raise UsageError(f"--duration = {args.duration!r}: must be a number of seconds > 0")
    scenario = load_scenario(args.config, require_gains=False)
    given = experiment_section(args.config)
    sc = ex.experiment_scenario(scenario)
    if given is None:
        lin = tune.linearise(scenario.controller.nominal, scenario.controller.actuation)
        spec = ex.default_spec(scenario.controller.nominal, lin.omega0,
                               duration_s=30.0 if args.duration is None else args.duration)
        noise, seed, columns = DEFAULT_NOISE, 0, ("phi", "theta", "v", "omega", "theta_dot")
    else:
        spec, noise, seed, columns = given
    spec, nominal_run = ex.safe_amplitudes(sc, spec, scenario.controller.nominal)
    print(f"wipcas experiment: {scenario.name}: lqr controller tuned for the nominal vehicle, "
          f"multisine {spec.f_lo:.3g}-{spec.f_hi:.3g} Hz ({spec.n_freq} sines), amplitudes "
          f"{spec.amp_common:.3g} (common) / {spec.amp_diff:.3g} (differential) N*m per wheel, "
          f"{spec.duration_s:g} s at {1 / spec.dt:g} Hz; simulated max|theta| = "
          f"{nominal_run.max_tilt:.3g} rad (limit {spec.tilt_limit:g})")
    head = ("# Identification experiment written by `wipcas experiment`: run this controller on the\n"
            "# robot with the [experiment] multisine added to the wheel torques, log t, tau_l, tau_r\n"
            "# and the measured states at 1/dt, then `wipcas identify` the log.\n")
    text = head + scenario_to_toml(sc) + experiment_toml(spec, noise, seed, columns)
    code = 0
    if args.log is not None:
        truth = scenario.vehicle if args.true is None else load_scenario(
            args.true, require_gains=False).vehicle
        run_ = ex.simulate_experiment(sc, spec, truth)
        cols = run_.columns(noise, seed)
        cols = {k: v for k, v in cols.items() if k in ("t", "tau_l", "tau_r") + tuple(columns)}
        comments = [f"simulated identification log of {args.out} on the [vehicle] of "
                    f"{args.true or args.config}; noise std {noise}, seed {seed}",
                    f"max|theta| = {run_.max_tilt:.4g} rad" + (" (FELL)" if run_.fell else "")]
        write_text_atomic(args.log, log_text(cols, comments), "toml", "experiment", "--log")
        print(f"  simulated log on the true vehicle: max|theta| = {run_.max_tilt:.3g} rad; "
              f"wrote {args.log}")
        if run_.fell:
            print("wipcas experiment: the simulated run FELL on the true vehicle")
            code = FELL
    out = write_text_atomic(args.out, text, "toml", "experiment")
    print(f"wrote {out}")
    return code
