"""C of the exported model functions (``wip_plant``, ``wip_matrices`` ...).

derive/ writes each function as ``<generated>/<name>.casadi`` with its
descriptive block (summary, generating command, versions, argument order)
appended as ``# `` lines, and lists them in ``manifest.json``.  This module
turns exactly those files into ``<generated>/c/<name>.c/.h`` (double), with the
same block as the header comment: data flows derive -> generated -> here, and
nothing is re-derived or retyped.
"""
from __future__ import annotations

import json
from pathlib import Path

import casadi as ca

from wipcas.cgen.writer import write_c

__all__ = ["casadi_header", "model_function_names", "write_model_c"]


def casadi_header(path: Path) -> list[str]:
    """The trailing block of ``#`` comment lines of a ``.casadi`` file written by derive/,
    without the leading ``#`` and space."""
    lines = Path(path).read_text(encoding="ascii").rstrip("\n").split("\n")
    k = len(lines)
    while k > 0 and lines[k - 1].startswith("#"):
        k -= 1
    if k == len(lines):
        raise ValueError(f"{path}: no descriptive '# ' block at the end (not written by derive/)")
    return [ln[2:] if ln.startswith("# ") else ln[1:] for ln in lines[k:]]


def model_function_names(generated: Path) -> list[str]:
    """Function names listed in ``<generated>/manifest.json``, in its order."""
    path = Path(generated) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `python -m derive --out {generated}` first")
    return [f["name"] for f in json.loads(path.read_text())["functions"]]


def write_model_c(generated: Path, cdir: Path | None = None) -> list[Path]:
    """``<cdir>/<name>.c/.h`` (default ``<generated>/c``) for every manifest function."""
    generated = Path(generated)
    cdir = Path(cdir) if cdir is not None else generated / "c"
    written = []
    for name in model_function_names(generated):
        path = generated / f"{name}.casadi"
        f = ca.Function.load(str(path))
        written += write_c(f, name, cdir, "double", casadi_header(path))
    return written
