"""``make validate``'s identification part (issue 19): MuJoCo logs written, then identified.

``python -m wipcas.io.idvalidate [--out DIR] [--duration S]`` (run by ``make validate``
after ``python -m wipcas.analysis.validate``; it lives in the io layer because it writes
files, which the analysis layer does not) runs, for each case of
:data:`wipcas.analysis.validate.ID_CASES` (two consistent rigid vehicles of different
size), the identification experiment in MuJoCo (:func:`wipcas.analysis.validate.
identification_log`: balancing lqr controller designed on the guess, multisine, sensor
noise added), and writes into ``DIR`` (default ``build/validate``; a new or empty directory,
or one wipcas wrote -- staged and swapped into place, :func:`wipcas.io.outdir.staged_dir`):

* ``<case>.csv``: the log, in the format of :mod:`wipcas.io.logs`, headed by wipcas's
  header line and comments giving the true parameters and the noise;
* ``<case>.toml``: the scenario to identify it with (``[vehicle]`` = the guess, ``[identify]
  free``), so ``wipcas identify --config DIR/<case>.toml --log DIR/<case>.csv --out ...``
  repeats the fit by hand;
* ``identification.md``: the table printed below.

Each log is read back from the file (:func:`wipcas.io.logs.read_log`) and identified
(:func:`wipcas.analysis.identify.identify`); the table gives, per vehicle and free
parameter, the truth, the estimate, the 95 % interval, the error and whether the truth is
inside.  Exit 0 when every parameter is within 3 % of the truth and inside its interval,
1 otherwise, 2 for a bad argument or an output directory wipcas may not replace.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from wipcas.analysis import identify as idf
from wipcas.analysis import validate as va
from wipcas.base.errors import UsageError
from wipcas.io.config import scenario_to_toml
from wipcas.io.logs import log_text, read_log
from wipcas.io.outdir import header, staged_dir

#: where ``make validate`` writes the logs
DEFAULT_OUT = "build/validate"
#: length of each MuJoCo log, s (8 s make about a minute of make validate on a shared machine;
#: docs/identify.md gives a 20 s run and the calibration of the intervals over noise seeds)
DEFAULT_DURATION = 8.0


def case_comments(case, spec) -> list[str]:
    """The comment lines of a case's log: what wrote it, the truth, the noise, the experiment."""
    truth = case.truth()
    return [f"MuJoCo identification log of the consistent rigid vehicle {case.name!r} "
            f"(wipcas.analysis.validate.ID_CASES): {case.vehicle}",
            "true parameters (RigidVehicle.params, exact): "
            + ", ".join(f"{k} = {v!r}" for k, v in truth.as_dict().items()),
            "sensor noise added (std, SI): " + ", ".join(f"{k} = {v:g}" for k, v in va.ID_NOISE.items())
            + f"; seed {case.seed}",
            f"experiment: lqr designed on the guess, circle R {case.radius:g} m at "
            f"{case.omega:g} rad/s, multisine "
            + ", ".join(f"{k} = {v:.6g}" for k, v in spec.as_dict().items()),
            "MuJoCo: semi-implicit Euler at 1e-4 s; controller and log at "
            f"{1 / spec.dt:g} Hz, torques held over each sample"]


def case_toml(case, esc) -> str:
    """The scenario file to identify the case's log with: the guess as [vehicle], [identify]."""
    text = scenario_to_toml(replace(esc, name=case.name))
    free = ", ".join(f'"{k}"' for k in case.free)
    return (f"# the guess ({', '.join(f'{k} x {f:g}' for k, f in case.guess_factors)} of the "
            "truth); the log holds the truth\n" + text + f"\n[identify]\nfree = [{free}]\n")


def run(out_dir, duration_s: float = DEFAULT_DURATION, cases=None, say=print):
    """Write the logs of ``cases`` (default :data:`wipcas.analysis.validate.ID_CASES`) into
    ``out_dir``, identify each from its file, and return the rows
    (:func:`wipcas.analysis.validate.id_rows`) and the final directory."""
    cases = va.ID_CASES if cases is None else cases
    rows = []
    with staged_dir(out_dir, "--out") as staging:
        for case in cases:
            t0 = time.perf_counter()
            esc, spec = va.id_experiment(case, duration_s)
            cols = va.identification_log(case.vehicle, esc, spec, noise=va.ID_NOISE,
                                         seed=case.seed)
            cols = {k: cols[k] for k in ("t", "tau_l", "tau_r", *va.ID_NOISE)}
            path = staging / f"{case.name}.csv"
            text = log_text(cols, case_comments(case, spec))
            path.write_text(header("toml", "validate") + "\n" + text, encoding="utf-8")
            (staging / f"{case.name}.toml").write_text(
                header("toml", "validate") + "\n" + case_toml(case, esc), encoding="utf-8")
            t1 = time.perf_counter()
            lg = replace(read_log(path), source=str(Path(out_dir) / path.name))
            r = idf.identify(idf.IdentifySpec(guess=case.guess(), free=case.free), [lg])
            rows += va.id_rows(case, r.table())
            say(f"{case.name}: {lg.t.size} samples of {list(lg.columns)} (MuJoCo "
                f"{t1 - t0:.1f} s), identified in {time.perf_counter() - t1:.1f} s, IPOPT "
                f"{r.status} after {r.iterations} iterations")
        md = (f"# MuJoCo identification logs ({duration_s:g} s each)\n\n" + va.id_table(rows)
              + f"\n\nCriterion: within {100 * va.ID_TOLERANCE:g} % of the truth and inside the "
              "95 % interval.\n")
        (staging / "identification.md").write_text(header("md", "validate") + "\n" + md,
                                                   encoding="utf-8")
    return rows


def main(argv=None) -> int:
    """The command line (module docstring); returns the exit code."""
    ap = argparse.ArgumentParser(prog="python -m wipcas.io.idvalidate",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=DEFAULT_OUT,
                    help=f"directory for the logs and the table (default {DEFAULT_OUT})")
    ap.add_argument("--duration", type=float, default=DEFAULT_DURATION,
                    help=f"length of each log, s (default {DEFAULT_DURATION:g})")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.duration) and 2.0 <= args.duration <= 600.0):
        print(f"wipcas.io.idvalidate: --duration = {args.duration}: must be in [2, 600] s",
              file=sys.stderr)
        return 2
    print(f"Identification from MuJoCo logs ({args.duration:g} s each, noise "
          + ", ".join(f"{k} {v:g}" for k, v in va.ID_NOISE.items()) + f") into {args.out}/")
    try:
        rows = run(args.out, args.duration)
    except UsageError as err:
        print(f"wipcas.io.idvalidate: {err}", file=sys.stderr)
        return 2
    print(va.id_table(rows))
    fails = va.id_check(rows)
    if fails:
        print("IDENTIFICATION FAILED:\n  " + "\n  ".join(fails))
        return 1
    print(f"identification passed: every parameter within {100 * va.ID_TOLERANCE:g} % of the "
          "truth and inside its 95 % interval")
    return 0


if __name__ == "__main__":
    sys.exit(main())
