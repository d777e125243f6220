"""`python -m derive --out generated` (what `make derive` runs).

Runs the derivation, checks every printed closed form of Yue et al. (2015)
against it, writes the report and exports the CasADi functions.  The C in
``<out>/c`` is written by the next step of `make derive`, ``python -m
wipcas.cgen`` (derive/ never imports wipcas).  `--check DIR` regenerates into
a temporary directory and compares everything but ``DIR/c`` byte by byte.
"""
from __future__ import annotations

import argparse
import filecmp
import json
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import sympy as sp

from . import checks, export, report
from .record import Record


#: generated/ is installed as the package ``wipcas_generated`` (setup.py maps it), so it
#: carries an __init__.py; wipcas.model finds the files with importlib.resources
PACKAGE_INIT = '''"""The model exported by derive/ (Yue et al. 2015), installed as package data.

Written by `{command}` with SymPy {sympy}, CasADi {casadi}.  Do not edit.
wipcas.model loads the *.casadi files from here with importlib.resources; the
repository's generated/ directory is this package (setup.py maps it).
"""
'''


def _stage(n: int, what: str, t0: float) -> None:
    """One progress line per stage (stderr, so that stdout keeps only the results)."""
    print(f"derive: [{n}/4] {what} ... (t = {time.perf_counter() - t0:.1f} s)",
          file=sys.stderr, flush=True)


def generate(out: Path) -> list[Path]:
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    init = out / "__init__.py"
    init.write_text(PACKAGE_INIT.format(command=export.COMMAND, sympy=sp.__version__,
                                        casadi=ca.__version__))
    _stage(1, "deriving the model and checking every printed closed form against it", t0)
    records = checks.run_all()
    _stage(2, f"exporting the CasADi functions into {out}", t0)
    written, manifest = export.write_all(out)
    _stage(3, "writing the derivation report", t0)
    written += report.write(out, records)
    written.append(init)
    _stage(4, "writing the manifest", t0)
    mpath = out / "manifest.json"
    mpath.write_text(json.dumps({
        "generated_by": f"{export.COMMAND}; SymPy {sp.__version__}, CasADi {ca.__version__}",
        "versions": {"sympy": sp.__version__, "casadi": ca.__version__},
        "orders": {"x": export.X_DOC, "u": export.U_DOC, "p": export.P_DOC},
        "functions": manifest,
    }, indent=2) + "\n")
    written.append(mpath)
    return written


#: written by the C step of `make derive` (python -m wipcas.cgen), which checks it
C_DIR = "c"


def _tree(d: Path):
    """Files of a generated tree, without c/ and Python's byte-code cache."""
    return sorted(n for n in (p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file())
                  if not n.startswith(C_DIR + "/") and "__pycache__" not in n.split("/"))


def check(committed: Path) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / "generated"
        generate(fresh)
        a, b = _tree(committed), _tree(fresh)
        problems = [f"only in {committed}: {n}" for n in sorted(set(a) - set(b))]
        problems += [f"missing from {committed}: {n}" for n in sorted(set(b) - set(a))]
        for n in sorted(set(a) & set(b)):
            if not filecmp.cmp(committed / n, fresh / n, shallow=False):
                problems.append(f"differs: {n}")
    if problems:
        print("generated/ is not what `make derive` produces:\n  " + "\n  ".join(problems))
        return 1
    print(f"generated/ (but c/) is byte-identical to a fresh `python -m derive` ({len(a)} files)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", type=Path, help="write everything into this directory")
    g.add_argument("--check", type=Path, help="regenerate and compare with this directory")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.check:
        return check(args.check)
    written = generate(args.out)
    recs = [Record(**r) for r in json.loads((args.out / "derivation_report.json").read_text())]
    print(f"derive: {report.summary_line(recs).replace('**', '')}; "
          f"{len(written)} files written to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
