"""``wipcas claims --runs DIR [DIR ...] --out FILE``: Section 6's claims on run directories."""
from __future__ import annotations

from pathlib import Path

NAME = "claims"
HELP = "check Section 6's claims on one or more run directories"
ORDER = 20


def add_arguments(p) -> None:
    """The options of ``wipcas claims``: ``--runs DIR [DIR ...]`` and ``--out FILE``."""
    p.add_argument("--runs", nargs="+", required=True, help="run directories of `wipcas sim`")
    p.add_argument("--out", required=True,
                   help="markdown file to write (new, or a file an earlier wipcas wrote)")


def _deviations(run_dir: Path) -> list[str]:
    """The deviations the run depends on, from its resolved scenario.toml (verified by
    read_run's manifest check); none listed if the run directory has no scenario.toml."""
    from wipcas.analysis import claims
    from wipcas.io.config import load_scenario
    path = run_dir / "scenario.toml"
    return claims.deviations(load_scenario(path)) if path.is_file() else []


def run(args) -> int:
    """Evaluate the claims on each run directory (each checked against its manifest) and
    write the Markdown table to ``--out``; prints one line of verdicts per run. Returns 0."""
    from wipcas.analysis import claims
    from wipcas.control import registry
    from wipcas.io.rundir import check_out_file, read_run, write_text_atomic

    check_out_file(args.out)
    runs = []
    for d in args.runs:
        cols, metrics = read_run(d)
        info = {**metrics, "deviations": _deviations(Path(d))}
        family = registry.find(metrics.get("variant"))     # None: a family not loaded here
        applicable = None if family is None else family.claims
        runs.append((metrics.get("scenario") or Path(d).name, info,
                     claims.evaluate(cols, metrics, applicable)))
    labels = [r[0] for r in runs]
    if len(set(labels)) < len(labels):  # same scenario twice: use the directories
        runs = [(str(d), m, c) for d, (_, m, c) in zip(args.runs, runs)]
    text = claims.to_markdown(runs)
    out = write_text_atomic(args.out, text, "md", "claims")
    for label, _, cl in runs:
        print(f"{label}: " + ", ".join(f"({c.key}) {c.verdict}" for c in cl))
    print(f"wrote {out}")
    return 0
