"""``wipcas identify --config VEHICLE.toml --log LOG.csv [--log ...] --out IDENTIFIED.toml``.

Fits the parameters ``[identify] free`` lists to measured-state logs
(:mod:`wipcas.io.logs`, :mod:`wipcas.analysis.identify`): identifiability first (the Fisher
information's singular values and the directions the logs do not determine), then multiple
shooting with IPOPT, then standard errors and 95 % intervals.  Writes IDENTIFIED.toml (the
scenario with the identified [vehicle] and a [montecarlo] vary from the intervals, for
``wipcas tune`` and ``wipcas mc``) and a report directory (``--report``, default
IDENTIFIED.report/) with identify.md and one residual figure per logged column, each
written atomically.  Raw sensor columns (gyro_*, accel_*, enc_*, duty_*, v_bat) are fitted
through wip_imu, wip_encoders and the DC motor model.
"""
from __future__ import annotations

NAME = "identify"
HELP = "identify the vehicle's free parameters from logs (with uncertainty)"
ORDER = 12


def add_arguments(p) -> None:
    """The options of ``wipcas identify``: ``--config``, one or more ``--log``, ``--out``,
    ``--report`` and the estimator's settings."""
    p.add_argument("--config", required=True,
                   help="scenario TOML with [vehicle] (measured values and guesses) and [identify]")
    p.add_argument("--log", required=True, action="append",
                   help="CSV log (t, tau_l, tau_r or duty_l, duty_r, measured states or raw sensor "
                        "columns); repeat for several logs")
    p.add_argument("--out", required=True,
                   help="identified scenario TOML to write (new, or a file an earlier wipcas wrote)")
    p.add_argument("--report", default=None,
                   help="report directory (identify.md, residual_<column>.png); default: "
                        "OUT without .toml, plus .report")


def report_dir(args):
    """The report directory: ``--report``, else ``OUT.report`` beside the identified file."""
    from pathlib import Path
    if args.report is not None:
        return Path(args.report)
    out = Path(args.out)
    return out.with_name((out.stem if out.suffix == ".toml" else out.name) + ".report")


def run(args) -> int:
    """Identify the free parameters from the logs, write the identified scenario and the
    report directory; returns an exit code of :mod:`wipcas.cli.exitcodes`."""
    from wipcas.analysis import identify as idf
    from wipcas.base.errors import UsageError
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.io.config import load_scenario
    from wipcas.io.idconfig import identified_toml, identify_spec
    from wipcas.io.logs import read_log
    from wipcas.io.outdir import check_out_dir, check_out_file, staged_dir, write_text_atomic
    from wipcas.io.identify_report import identify_markdown, write_residual_figures

    check_out_file(args.out)
    rep = report_dir(args)
    check_out_dir(rep, "--report")
    scenario = load_scenario(args.config, require_gains=False)
    spec = identify_spec(args.config, scenario)
    logs = [read_log(p) for p in args.log]
    try:
        idf.check_logs(logs, spec)
    except ValueError as err:
        raise UsageError(f"--log: {err}") from None
    print(f"wipcas identify: {scenario.name}: free {list(spec.free)} from {len(logs)} log(s), "
          f"{sum(lg.t.size for lg in logs)} samples of {list(logs[0].columns)}")
    result = idf.identify(spec, logs, progress=lambda m: print(f"  {m}"))
    raise_if_interrupted()
    if result.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
        print(f"  WARNING: IPOPT did not converge ({result.status}); the values below are its "
              "last iterate (a longer log, a better guess or a larger [identify] max_iter may help)")
    for line in idf.advice(result.posterior, result.problem.columns):
        print(f"  NOT IDENTIFIABLE: {line}")
    for row in result.table():
        if row["reported"]:
            print(f"  {row['name']} = {row['value']:.6g} +- {row['se']:.3g} "
                  f"(95 %: {row['lo']:.6g} .. {row['hi']:.6g}; guess {row['guess']:.6g})")
        else:
            print(f"  {row['name']}: not identifiable from these logs (no value reported)")
    text = identified_toml(scenario, result, logs)
    md = identify_markdown(scenario, result, logs, args)
    with staged_dir(rep, "--report") as staging:
        (staging / "identify.md").write_text(md, encoding="utf-8")
        write_residual_figures(result, staging)
    out = write_text_atomic(args.out, text, "toml", "identify")
    print(f"wrote {out} and {rep}/ (identify.md, residual figures)")
    return 0
