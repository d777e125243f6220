"""``wipcas roa --config FILE --theta LO:HI:N --theta-dot LO:HI:N --out DIR``: the region
of attraction over a grid of initial (theta, theta_dot).

Exit status 0 when the grid ran (whatever the outcomes); 2 on a configuration or usage error;
69 when the backend lost its workers or scheduler: the points finished are then written as a
*partial* result (roa.csv of those points and partial.json, no roa.png).
"""
from __future__ import annotations

import math
import re
import sys

from wipcas.cli import exitcodes
from wipcas.cli.commands._study import add_backend_arguments

NAME = "roa"
HELP = "region of attraction over a grid of initial (theta, theta_dot): roa.csv, roa.png"
ORDER = 30


#: argparse takes "-0.3:0.3:21" for an option; a grid starting with a negative number is a value.
_NEGATIVE_GRID = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(:.*)?$")


def add_arguments(p) -> None:
    p._negative_number_matcher = _NEGATIVE_GRID   # so that `--theta -0.3:0.3:21` parses
    p.add_argument("--config", required=True, help="scenario TOML file")
    p.add_argument("--theta", required=True, metavar="LO:HI:N", help="grid of theta(0), rad")
    p.add_argument("--theta-dot", required=True, metavar="LO:HI:N", help="grid of theta_dot(0), rad/s")
    p.add_argument("--out", required=True, help="directory to write (replaced atomically when complete)")
    add_backend_arguments(p)


def run(args) -> int:
    from wipcas.studies.backends import make_backend
    from wipcas.studies.batch import RESULT_COLUMNS
    from wipcas.io.config import load_scenario
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.studies.stats import partial_fields
    from wipcas.sim.outcome import OUTCOMES
    from wipcas.studies.montecarlo import PartialStudy
    from wipcas.io.rundir import check_out_dir, staged_dir
    from wipcas.studies.roa import COLUMNS, parse_grid, run_roa
    from wipcas.studies.figures import roa_heatmap
    from wipcas.io.tables import write_json, write_rows

    theta = parse_grid("--theta", args.theta, limit=math.pi / 2)
    theta_dot = parse_grid("--theta-dot", args.theta_dot)
    scenario = load_scenario(args.config)
    check_out_dir(args.out)
    backend = make_backend(args.workers, args.scheduler, args.dask_timeout)
    try:
        rows, wall = run_roa(scenario, theta, theta_dot, backend, quiet=args.quiet)
    except PartialStudy as lost:
        raise_if_interrupted()
        n = len(theta) * len(theta_dot)
        with staged_dir(args.out) as d:
            write_rows(lost.rows, [*COLUMNS, *RESULT_COLUMNS], d / "roa.csv")
            write_json({**partial_fields(len(lost.rows), n, str(lost)), "scenario": scenario.name,
                        "wall_time_s": lost.wall_time_s, "backend": backend.name}, d / "partial.json")
        print(f"wipcas: error: the study lost its workers: {lost}; wrote the {len(lost.rows)} of "
              f"{n} grid points finished to {args.out} as a partial result (partial.json, "
              f"{lost.n_missing} points missing, no roa.png)", file=sys.stderr)
        return exitcodes.UNAVAILABLE
    finally:
        backend.close()
    raise_if_interrupted()
    with staged_dir(args.out) as d:
        write_rows(rows, [*COLUMNS, *RESULT_COLUMNS], d / "roa.csv")
        roa_heatmap(theta, theta_dot, rows, f"{scenario.name}: region of attraction "
                    f"({len(theta)} x {len(theta_dot)} initial states)", d / "roa.png")
    counts = ", ".join(f"{sum(r['outcome'] == o for r in rows)} {o}" for o in OUTCOMES)
    print(f"{scenario.name}: {len(rows)} initial states: {counts}; wall {wall:.2f} s "
          f"({backend.name}); wrote {args.out}: roa.csv, roa.png")
    return 0
