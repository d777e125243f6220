"""Old flat module paths (wipcas 0.1: ``wipcas.closedloop``, ``wipcas.config``, ...) as
aliases of their new homes in the layered subpackages, for one release.

``import wipcas.closedloop`` gives the very module object ``wipcas.sim.closedloop`` (one
module, not a copy: monkeypatching either name patches both).  New code imports the new
paths; tests/test_layering.py forbids the old ones inside wipcas/.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys

#: old module -> new module (``wipcas.model`` and ``wipcas.cli`` are packages now and
#: re-export what the old modules had)
ALIASES = {
    "wipcas.errors": "wipcas.base.errors",
    "wipcas.options": "wipcas.base.options",
    "wipcas.interrupt": "wipcas.base.interrupt",
    "wipcas.figures": "wipcas.plots.figures",
    "wipcas.params": "wipcas.model.params",
    "wipcas.trajectory": "wipcas.control.trajectory",
    "wipcas.planner": "wipcas.control.planner",
    "wipcas.fuzzy": "wipcas.control.fuzzy",
    "wipcas.lqr": "wipcas.control.lqr",
    "wipcas.controllers": "wipcas.control.controllers",
    "wipcas.tune": "wipcas.design.tune",
    "wipcas.scenario": "wipcas.sim.scenario",
    "wipcas.closedloop": "wipcas.sim.closedloop",
    "wipcas.compiler": "wipcas.sim.compiler",
    "wipcas.integration": "wipcas.sim.integration",
    "wipcas.discrete": "wipcas.sim.discrete",
    "wipcas.metrics": "wipcas.sim.metrics",
    "wipcas.claims": "wipcas.analysis.claims",
    "wipcas.compare": "wipcas.analysis.compare",
    "wipcas.validate": "wipcas.analysis.validate",
    "wipcas.mcspec": "wipcas.studies.spec",
    "wipcas.sampling": "wipcas.studies.sampling",
    "wipcas.batch": "wipcas.studies.batch",
    "wipcas.backends": "wipcas.studies.backends",
    "wipcas.montecarlo": "wipcas.studies.montecarlo",
    "wipcas.roa": "wipcas.studies.roa",
    "wipcas.mcstats": "wipcas.studies.stats",
    "wipcas.studyfigures": "wipcas.studies.figures",
    "wipcas.config": "wipcas.io.config",
    "wipcas.scenario_files": "wipcas.io.shipped",
    "wipcas.outputs": "wipcas.io.rundir",
    "wipcas.outdir": "wipcas.io.outdir",
    "wipcas.studyio": "wipcas.io.tables",
    "wipcas.exitcodes": "wipcas.cli.exitcodes",
    "wipcas.commands": "wipcas.cli.commands",
}


def _target(fullname: str) -> str | None:
    for old, new in ALIASES.items():
        if fullname == old or fullname.startswith(old + "."):
            return new + fullname[len(old):]
    return None


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, target: str):
        self.target = target

    def create_module(self, spec):
        return importlib.import_module(self.target)

    def exec_module(self, module):
        pass                                   # already executed under its new name


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith("wipcas."):
            return None
        new = _target(fullname)
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, _AliasLoader(new))


def install() -> None:
    """Put the alias finder first on ``sys.meta_path`` (once).  First, because the path
    finder would otherwise load ``wipcas.commands.sim`` a second time from the aliased
    package's directory, as another module object; its first test is a prefix check, so
    it costs nothing on other imports."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder())
