"""Command line: ``wipcas sim --config FILE --out DIR`` and
``wipcas claims --runs DIR [DIR ...] --out FILE``.

Exit status: 0 on a completed run -- also when the vehicle falls or the
integrator stops, since that is a result, reported in the summary; 2 on a
configuration or usage error (message, no traceback).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _sim(args) -> int:
    from .closedloop import simulate
    from .config import ConfigError, load_scenario
    from .outputs import summary_line, write_run

    try:
        scenario = load_scenario(args.config)
    except ConfigError as err:
        print(f"wipcas: config error: {err}", file=sys.stderr)
        return 2
    result = simulate(scenario)
    metrics = write_run(result, args.out)
    print(summary_line(metrics))
    return 0


def _claims(args) -> int:
    from . import claims
    from .outputs import read_run

    runs = []
    for d in args.runs:
        try:
            cols, metrics = read_run(d)
        except FileNotFoundError as err:
            print(f"wipcas: {err}", file=sys.stderr)
            return 2
        runs.append((metrics.get("scenario") or Path(d).name, metrics, claims.evaluate(cols, metrics)))
    labels = [r[0] for r in runs]
    if len(set(labels)) < len(labels):  # same scenario twice: use the directories
        runs = [(str(d), m, c) for d, (_, m, c) in zip(args.runs, runs)]
    text = claims.to_markdown(runs)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    for label, _, cl in runs:
        print(f"{label}: " + ", ".join(f"({c.key}) {c.verdict}" for c in cl))
    print(f"wrote {out}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="wipcas", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sim", help="run one scenario and write its run directory")
    p.add_argument("--config", required=True, help="scenario TOML file (see scenarios/)")
    p.add_argument("--out", required=True, help="run directory to write")
    p.set_defaults(func=_sim)
    p = sub.add_parser("claims", help="check Section 6's claims on one or more run directories")
    p.add_argument("--runs", nargs="+", required=True, help="run directories of `wipcas sim`")
    p.add_argument("--out", required=True, help="markdown file to write")
    p.set_defaults(func=_claims)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
