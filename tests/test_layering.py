"""Layering (issue 9, section 5): data flows derive/ -> generated/ -> wipcas/.

derive/ (SymPy -> CasADi) never imports wipcas, and wipcas never imports derive:
checked statically over every module's imports, and at run time for the
entry point of `make derive`."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package, forbidden", [("derive", "wipcas"), ("wipcas", "derive")])
def test_no_import_across_the_layers(package, forbidden):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files
    bad = [str(f.relative_to(ROOT)) for f in files if forbidden in _imported_top_levels(f)]
    assert not bad, f"{package}/ imports {forbidden}: {bad}"


def test_derive_entry_point_loads_no_wipcas():
    code = ("import sys, derive.__main__, derive.export, derive.checks, derive.report; "
            "bad = sorted(m for m in sys.modules if m == 'wipcas' or m.startswith('wipcas.')); "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
