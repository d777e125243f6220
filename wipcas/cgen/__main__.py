"""`python -m wipcas.cgen --generated generated`: the C step of `make derive`.

Writes ``<generated>/c/``: the C of every model function derive/ exported
(``manifest.json``, from the ``.casadi`` files) and the firmware steps of the
paper scenario (:mod:`wipcas.cgen.firmware`).  ``--check DIR`` writes them
into a temporary directory from ``DIR``'s model files and compares ``DIR/c``
byte by byte (`make check-generated` runs it after ``python -m derive --check``,
which compares everything else).
"""
from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
import time
from pathlib import Path

COMMAND = "make derive  (python -m wipcas.cgen --generated generated)"


def generate(generated: Path, cdir: Path | None = None) -> list[Path]:
    from wipcas.cgen.firmware import write_firmware
    from wipcas.cgen.model_c import write_model_c
    generated = Path(generated)
    cdir = Path(cdir) if cdir is not None else generated / "c"
    written = write_model_c(generated, cdir)
    written += write_firmware(cdir, command=COMMAND, generated=generated)
    return written


def _tree(d: Path) -> list[str]:
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file())


def check(generated: Path) -> int:
    committed = Path(generated) / "c"
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp) / "c"
        generate(generated, fresh)
        a, b = _tree(committed), _tree(fresh)
        problems = [f"only in {committed}: {n}" for n in sorted(set(a) - set(b))]
        problems += [f"missing from {committed}: {n}" for n in sorted(set(b) - set(a))]
        problems += [f"differs: {committed / n}" for n in sorted(set(a) & set(b))
                     if not filecmp.cmp(committed / n, fresh / n, shallow=False)]
    if problems:
        print(f"{committed} is not what `make derive` produces:\n  " + "\n  ".join(problems))
        return 1
    print(f"{committed} is byte-identical to a fresh `{COMMAND}` ({len(a)} files)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wipcas.cgen", description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--generated", type=Path, help="write <DIR>/c from the model files in DIR")
    g.add_argument("--check", type=Path, help="regenerate <DIR>/c and compare byte by byte")
    args = ap.parse_args(argv)
    if args.check:
        return check(args.check)
    t0 = time.perf_counter()
    written = generate(args.generated)
    print(f"wipcas.cgen: {len(written)} C files written to {args.generated / 'c'} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
