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


# --------------------------------------------------------------------------- wipcas/ layers
#: The layers of wipcas/, lowest first (docs: developer notes, "Layering").  A module may
#: import modules of its own subpackage and of strictly lower layers; siblings of one rank
#: (analysis, studies, cgen) do not import each other.  "top" is wipcas/__init__.py,
#: __main__.py and _compat.py, which may import anything.
LAYERS = {
    "base": 0, "plots": 0,
    "model": 1,
    "control": 2,
    "design": 3,
    "sim": 4,
    "analysis": 5, "studies": 5, "cgen": 5,
    "io": 6,
    "cli": 7,
    "top": 8,
}


def _module_name(pkg_root: Path, path: Path) -> tuple[str, bool]:
    rel = path.relative_to(pkg_root.parent).with_suffix("")
    parts = rel.parts
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _resolve(cur: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = cur.split(".")
    if not is_pkg:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(pkg_root: Path) -> dict[str, set[str]]:
    """{module: wipcas modules it imports}, counting every import statement of the file:
    module level, function-local and conditional alike.  ``from pkg import name`` counts as
    an import of ``pkg.name`` when that is a module, else of ``pkg``."""
    files = {}
    for p in sorted(pkg_root.rglob("*.py")):
        name, is_pkg = _module_name(pkg_root, p)
        files[name] = (p, is_pkg)
    graph = {}
    for name, (p, is_pkg) in files.items():
        deps = set()
        for node in ast.walk(ast.parse(p.read_text(), filename=str(p))):
            if isinstance(node, ast.ImportFrom):
                target = _resolve(name, is_pkg, node)
                if target.split(".")[0] != "wipcas":
                    continue
                for a in node.names:
                    full = f"{target}.{a.name}"
                    deps.add(full if full in files else target)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.split(".")[0] == "wipcas"}
        graph[name] = {d for d in deps if d != name}
    return graph


def layer_of(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] in ("__main__", "_compat"):
        return "top"
    return parts[1]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layering_violations(pkg_root: Path) -> list[str]:
    """Every import cycle, every import that goes up (or sideways between siblings) in
    LAYERS, every import of a path that is not a module of the tree (an old alias), and
    every subpackage LAYERS does not know."""
    graph = import_graph(pkg_root)
    bad = [f"cycle: {' -> '.join(c)}" for c in cycles(graph)]
    for mod, deps in sorted(graph.items()):
        la = layer_of(mod)
        if la not in LAYERS:
            bad.append(f"{mod}: subpackage {la!r} is not in the layer table")
            continue
        for dep in sorted(deps):
            lb = layer_of(dep)
            if dep not in graph:
                bad.append(f"{mod} imports {dep}, which is not a module of the tree (an old path?)")
            elif lb == la:
                continue
            elif lb not in LAYERS or LAYERS[lb] >= LAYERS[la]:
                bad.append(f"{mod} ({la}, rank {LAYERS[la]}) imports {dep} "
                           f"({lb}, rank {LAYERS.get(lb)})")
    return bad


def test_wipcas_layers_are_one_way_and_acyclic():
    bad = layering_violations(ROOT / "wipcas")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module, added", [
    # an upward import, function-local, that also closes a cycle
    ("model/params.py", "def _late():\n    from wipcas.sim.closedloop import ClosedLoop\n"),
    # a cycle inside one subpackage
    ("sim/integrators/common.py", "from wipcas.sim import scenario\n"),   # scenario -> integrators -> common
    # a sideways import between siblings of one rank
    ("analysis/claims.py", "import wipcas.studies.stats\n"),
    # an old flat path (an alias of _compat, not a module of the tree)
    ("sim/metrics.py", "from wipcas.closedloop import ClosedLoop\n"),
])
def test_layering_check_catches_a_new_violation(tmp_path, module, added):
    import shutil
    copy = tmp_path / "wipcas"
    shutil.copytree(ROOT / "wipcas", copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = set(layering_violations(copy))
    with open(copy / module, "a") as fh:
        fh.write("\n" + added)
    new = set(layering_violations(copy)) - before
    assert new, f"adding {added!r} to {module} was not caught"
