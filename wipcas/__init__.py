"""wipcas: the wheeled inverted pendulum of Yue et al. (2015) -- derived model, closed loop,
figures and claims.

    import wipcas
    sc = wipcas.load_scenario("scenarios/paper.toml")   # or wipcas.Scenario.paper()
    res = wipcas.simulate(sc)
    res.t, res.states, res.columns, res.metrics          # (N,), (N, 7), dict, dict
    figs = res.plot()                                    # matplotlib Figures

Exports (loaded on first use, so ``import wipcas`` stays light): ``Scenario``,
``Params``, ``simulate``, ``load_scenario``, ``SimResult``, ``ConfigError``,
``figures`` (the figure functions: ``plot_all``, ``write_figures``, ...), and
``__version__``.  Importing wipcas never changes matplotlib's backend.

Three function-level API modules (issue 20), each also importable as ``import wipcas.tune``
etc. (the same module objects as their new paths):

    wipcas.tune.tune(scenario)           -> the scenario with designed gains (wipcas.design.tune)
    wipcas.montecarlo.study(scenario)    -> Study: .runs (table), .summary (wipcas.studies.montecarlo)
    wipcas.compare.compare(scenario)     -> {variant: row}                (wipcas.analysis.compare)

``SimResult.to_pandas()`` gives the columns as a DataFrame with units in ``df.attrs["units"]``
(pandas is optional: the ``pandas`` extra).
"""
from __future__ import annotations

import importlib

from wipcas import _compat

_compat.install()          # the old flat module paths (wipcas.closedloop, ...) as aliases


def _version() -> str:
    from wipcas.base.version import version
    return version()


_EXPORTS = {
    "Scenario": ("sim.scenario", "Scenario"),
    "SimOptions": ("sim.scenario", "SimOptions"),
    "Initial": ("sim.scenario", "Initial"),
    "Params": ("model.params", "Params"),
    "simulate": ("sim.run", "simulate"),
    "simulate_batch": ("sim.run", "simulate_batch"),
    "SimResult": ("sim.result", "SimResult"),
    "load_scenario": ("io.config", "load_scenario"),
    "ConfigError": ("io.config", "ConfigError"),
    "make_trajectory": ("control.trajectory", "make_trajectory"),
    "plot_all": ("plots.figures", "plot_all"),
    "write_figures": ("plots.figures", "write_figures"),
    "figures": ("plots.figures", None),
    # the function-level API modules: wipcas.tune.tune, wipcas.montecarlo.study,
    # wipcas.compare.compare (the modules are also the old flat paths' aliases)
    "tune": ("design.tune", None),
    "montecarlo": ("studies.montecarlo", None),
    "compare": ("analysis.compare", None),
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    """PEP 562: load an export on first use (``import wipcas`` imports nothing heavy,
    so that ``wipcas``'s signal handlers are set before numpy, CasADi or matplotlib load)."""
    if name == "__version__":
        value = globals()["__version__"] = _version()
        return value
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        if f"{__name__}.{name}" in _compat.ALIASES:      # wipcas.closedloop etc. (old paths)
            return importlib.import_module(f"{__name__}.{name}")
        raise AttributeError(f"module 'wipcas' has no attribute {name!r}") from None
    mod = importlib.import_module(f"{__name__}.{module}")
    if name in ("simulate", "simulate_batch"):   # implementation = "firmware" needs the C writer
        importlib.import_module(f"{__name__}.cgen.sil")
        importlib.import_module(f"{__name__}.cgen.hil")      # and "qemu" its QEMU driver
    value = mod if attr is None else getattr(mod, attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
