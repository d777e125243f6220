"""``wipcas mc --config FILE --n N --seed S --out DIR``: a Monte Carlo study of a scenario.

Exit status 0 when the study ran, whatever the runs' outcomes (they are its results,
counted in summary.json); 2 on a configuration or usage error; 69 when the backend lost
its workers or scheduler: the runs finished are then written as a *partial* study
(summary.json ``"partial": true``, ``n_done``, ``n_missing``, ``note``).
"""
from __future__ import annotations

import sys
from pathlib import Path

from wipcas.cli import exitcodes
from wipcas.cli.commands._study import add_backend_arguments

NAME = "mc"
HELP = "Monte Carlo study of a scenario ([montecarlo]): runs.csv, summary.json, figures"
ORDER = 20


def add_arguments(p) -> None:
    """The options of ``wipcas mc``: ``--config``, ``--n``, ``--seed``, ``--out``,
    ``--export-run`` and the backend options (``--workers``, ``--scheduler``, ...)."""
    p.add_argument("--config", required=True, help="scenario TOML file, usually with [montecarlo]")
    p.add_argument("--n", type=int, default=None, help="number of runs (default: [montecarlo] n, else 100)")
    p.add_argument("--seed", type=int, default=None, help="master seed (default: [montecarlo] seed, else 0)")
    p.add_argument("--out", required=True,
                   help="study directory to write (replaced atomically when complete); with "
                        "--export-run: the file to write if it ends in .toml and is not an "
                        "existing directory, else the directory that receives run_K.toml")
    p.add_argument("--export-run", type=int, default=None, metavar="K",
                   help="do not run the study: write run K as a plain scenario file "
                        "(OUT, or OUT/run_K.toml) that `wipcas sim` reproduces")
    add_backend_arguments(p)


def run(args) -> int:
    """Run the Monte Carlo study (or write one run as a scenario file with
    ``--export-run``) and write runs.csv, summary.json and the figures. Returns 0; exit 69
    (with a partial study written) when the backend loses its workers."""
    from wipcas.studies.backends import make_backend
    from wipcas.studies.batch import RESULT_COLUMNS
    from wipcas.io.config import load_scenario, scenario_to_toml
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.studies.stats import partial_fields, summarise, summary_text
    from wipcas.studies.montecarlo import PartialStudy, export_scenario, run_study, study_spec
    from wipcas.io.rundir import check_out_dir, export_path, staged_dir, write_text_atomic
    from wipcas.io.tables import write_json, write_rows

    import math

    from wipcas.io.config import ConfigError
    from wipcas.sim.scenario import Implementation

    scenario = load_scenario(args.config)
    if scenario.implementation.is_firmware or scenario.sampled:
        import wipcas.cgen.sil  # noqa: F401  (the firmware's kit: registers the C writer)
    if scenario.implementation is Implementation.QEMU:
        raise ConfigError(f"{args.config}: [controller] implementation = \"qemu\" runs one short "
                          "scenario under QEMU (wipcas sim); wipcas mc takes \"model\" or \"firmware\"")
    spec = study_spec(scenario, args.n, args.seed)
    if (scenario.implementation is Implementation.FIRMWARE and spec.torque_limit is None
            and not math.isfinite(scenario.controller.torque_limit)):
        raise ConfigError(f"{args.config}: [controller] implementation = \"firmware\" needs a "
                          "finite torque limit: set [controller] torque_limit or [montecarlo] "
                          "torque_limit (N*m per wheel; the firmware saturates to it)")
    if args.export_run is not None:
        run_k = export_scenario(scenario, spec, args.export_run)
        path = write_text_atomic(export_path(Path(args.out), f"run_{args.export_run}.toml"),
                                 scenario_to_toml(run_k), "toml", f"mc --export-run {args.export_run}")
        print(f"wrote {path} (run {args.export_run} of n = {spec.n}, seed {spec.seed})")
        return 0
    check_out_dir(args.out)            # before the study, not after it
    if not spec.names and not (spec.sensor_noise or scenario.noise).active:
        print(f"wipcas: note: {args.config} has no [montecarlo] vary/initial and no sensor noise: "
              "every run is the same scenario", file=sys.stderr)
    backend = make_backend(args.workers, args.scheduler, args.dask_timeout)
    backend.meanwhile(_import_figures)     # matplotlib (0.5 s) while the workers run
    partial = None
    try:
        rows, wall = run_study(scenario, spec, backend, quiet=args.quiet)
    except PartialStudy as lost:
        raise_if_interrupted()
        partial, rows, wall = lost, lost.rows, lost.wall_time_s
    finally:
        backend.close()
    raise_if_interrupted()
    fields = None if partial is None else partial_fields(len(rows), spec.n, str(partial))
    summary = summarise(rows, wall, backend.name, fields)
    summary.update(scenario=scenario.name, seed=spec.seed, distribution=spec.distribution.value)
    title = (f"{scenario.name}: {spec.n} runs, seed {spec.seed}, {spec.distribution.value}"
             + ("" if partial is None else f" (PARTIAL: {len(rows)} done)"))
    with staged_dir(args.out) as d:
        write_rows(rows, ["run", *spec.names, *RESULT_COLUMNS], d / "runs.csv")
        write_json(summary, d / "summary.json")
        if rows:
            draw_figures(rows, list(spec.names), title, d)
    if partial is not None:
        print(f"wipcas: error: the study lost its workers: {partial}; wrote the {len(rows)} of "
              f"{spec.n} runs finished to {args.out} as a partial study (summary.json "
              f"\"partial\": true, {partial.n_missing} runs missing)", file=sys.stderr)
        return exitcodes.UNAVAILABLE
    print(summary_text(summary))
    print(f"wrote {args.out}: runs.csv, summary.json, settle_time_hist.png, outcome_vs_parameters.png")
    return 0


def _import_figures() -> None:
    """Import the figure module (matplotlib), so that drawing after the runs starts at once
    (and the histogram's forked child inherits it)."""
    import wipcas.studies.figures  # noqa: F401


#: a figure child still running after this long is killed and its figure drawn here (never a
#: hang: a fork copies no other thread, but a lock a library took at import could be held)
CHILD_FIGURE_TIMEOUT_S = 120.0


def _reap(pid: int, timeout: float) -> int | None:
    """The child's wait status, or None after killing it when it outlives ``timeout`` s."""
    import os
    import signal
    import time
    end = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        if time.monotonic() > end:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
            os.waitpid(pid, 0)
            return None
        time.sleep(0.01)


def draw_figures(rows: list, names: list, title: str, d: Path, fork: bool | None = None) -> None:
    """``settle_time_hist.png`` and ``outcome_vs_parameters.png`` in ``d``.  Where the
    process can fork (and runs no other thread), the histogram is drawn by a child process
    while this one draws the scatter: each imports matplotlib and draws its own figure, so
    the figures take about the time of the larger one instead of both (the same files;
    a child that fails is replaced by drawing its figure here).  ``fork``: None decides as
    above, True forks wherever the platform can (tests), False draws both here."""
    import os
    import threading
    hist = d / "settle_time_hist.png"
    pid = None
    if fork is None:
        fork = threading.active_count() == 1 and (os.cpu_count() or 1) > 1
    if fork and hasattr(os, "fork"):
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:                       # the child: the histogram, then leave at once
            code = 1
            try:
                from wipcas.studies.figures import settle_histogram
                settle_histogram(rows, title, hist)
                code = 0
            except BaseException:          # noqa: BLE001  (the parent draws it instead)
                pass
            finally:
                os._exit(code)
    status = None
    try:
        from wipcas.studies.figures import outcome_scatter, settle_histogram
        outcome_scatter(rows, names, title, d / "outcome_vs_parameters.png")
    except BaseException:
        if pid is not None:                # an error or a signal: the child goes too
            import signal
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
            os.waitpid(pid, 0)
        raise
    if pid is not None:
        status = _reap(pid, CHILD_FIGURE_TIMEOUT_S)
    if status != 0 or not hist.is_file():
        settle_histogram(rows, title, hist)
