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
"""
from __future__ import annotations

import importlib


def _version() -> str:
    from importlib import metadata
    try:
        return metadata.version("wipcas")
    except metadata.PackageNotFoundError:      # a source tree that is not installed
        import tomllib
        from pathlib import Path
        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        try:
            return tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"]
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "unknown"


_EXPORTS = {
    "Scenario": ("scenario", "Scenario"),
    "SimOptions": ("scenario", "SimOptions"),
    "Initial": ("scenario", "Initial"),
    "Params": ("params", "Params"),
    "simulate": ("closedloop", "simulate"),
    "SimResult": ("closedloop", "SimResult"),
    "load_scenario": ("config", "load_scenario"),
    "ConfigError": ("config", "ConfigError"),
    "make_trajectory": ("trajectory", "make_trajectory"),
    "plot_all": ("figures", "plot_all"),
    "write_figures": ("figures", "write_figures"),
    "figures": ("figures", None),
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
        raise AttributeError(f"module 'wipcas' has no attribute {name!r}") from None
    mod = importlib.import_module(f"{__name__}.{module}")
    value = mod if attr is None else getattr(mod, attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
