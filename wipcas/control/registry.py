"""The controller registry: a controller is one module plus one :func:`register` call.

A :class:`ControllerFamily` declares everything the rest of wipcas needs to know about a
controller (docs/controllers.md): its name (the ``[controller] variant`` of a scenario),
its gains dataclass and defaults, its adaptive state, the names of its parameter vector
``c``, its law in CasADi SX, the initial adaptive state, the gains it uses, its
diagnostic columns, the figures and claims that apply, an optional tuning method and an
optional firmware support.  Every dispatch site asks the family::

    family = registry.get(scenario.controller.variant)
    tau, a_dot, diag = family.law(structure, t, y, a, ref, c)

The law's parameter vector is ``c = [nominal Params (PARAM_NAMES order), gains (field
order of the gains dataclass), extra entries (family.extra_names)]``; :func:`gains_view`
reads the gains from it by name.

Built-in families (``wipcas.control.laws``): ``printed``, ``corrected`` (adaptive fuzzy,
Yue et al. (2015) Section 5) and ``lqr``.  Families from outside the package register
themselves with :func:`register` when their module is imported; :func:`load_plugins`
imports the modules named in the environment variable ``WIPCAS_PLUGINS``
(comma-separated) and those of the entry-point group ``wipcas.controllers``.  ``get``
loads them on a miss, so a worker process started by ``spawn`` (or a Dask worker) that
inherits the environment finds the same families.
"""
from __future__ import annotations

import dataclasses
import importlib
import os
import re
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from wipcas.base.errors import UsageError
from wipcas.base.options import Option
from wipcas.control.fuzzy import FuzzySystem
from wipcas.model.exported import Actuation
from wipcas.model.params import PARAM_NAMES

__all__ = ["ControllerFamily", "ControllerVariant", "ControllerStructure", "FirmwareSupport", "PluginError",
           "register", "unregister", "get", "find", "names", "load_plugins", "gains_view",
           "gain_names", "gains_dict", "gains_vector", "PLUGINS_ENV", "ENTRY_POINT_GROUP",
           "CLAIM_KEYS", "FIGURE_IDS"]

#: environment variable naming plug-in modules (comma-separated), imported by the CLI
PLUGINS_ENV = "WIPCAS_PLUGINS"
#: entry-point group of plug-in modules (``importlib.metadata``)
ENTRY_POINT_GROUP = "wipcas.controllers"
#: the built-in families live in these modules (imported on first use)
BUILTIN_MODULES = ("wipcas.control.laws.adaptive_fuzzy", "wipcas.control.laws.lqr")
#: the claims of Section 6 a family may declare (``wipcas.analysis.claims.STATEMENTS``)
CLAIM_KEYS = ("a", "b", "c", "d", "d_s", "e", "fig5", "fig7")
#: the figures a family may declare (``wipcas.plots.figures.FIGURE_BUILDERS``)
FIGURE_IDS = ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig9_fv_gv",
              "fig9_fs_gs", "fig10_fw_gw", "fig_torques")
#: the tuning methods of ``wipcas.design.tune`` a family may name (or give a callable)
TUNING_METHODS = ("pole_placement", "bryson")

#: [controller] keys that are not gains (a gains field may not be called so)
RESERVED_KEYS = ("variant", "nominal", "actuation", "torque_limit", "gains")

_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")


class PluginError(UsageError):
    """A plug-in module named in WIPCAS_PLUGINS or the entry points could not be imported."""


@dataclass(frozen=True)
class FirmwareSupport:
    """What ``wipcas codegen`` needs of a family beyond its law: the lines describing the
    controller step in the generated header (``{suf}``, ``{n_blocks}`` and ``{n_rules}``
    are filled in), and the range wip_config checks each gain against."""

    description: tuple[str, ...]
    """Header lines of ``wip_controller_step``; placeholders {suf}, {n_blocks}, {n_rules}."""
    init_description: tuple[str, ...] = ()
    """Header lines after ``wip_controller_init{suf}(c) -> a0[n]:`` (how a0 is formed)."""
    gain_range: tuple[float, float] = (1e-9, 1e6)
    """[lo, hi] of every gain in wip_config (the firmware refuses values outside)."""


@dataclass(frozen=True)
class ControllerFamily:
    """One controller family (see the module docstring and docs/controllers.md).

    Callables get the :class:`ControllerStructure` (variant, believed actuation, fuzzy
    system) and the parameter vector ``c`` (CasADi SX/MX/DM); they must build the same
    graph for the same structure and never bake a user-variable number into it."""

    name: str
    """Registry key and ``[controller] variant``: lower case, ``[a-z][a-z0-9_]*``."""
    gains: type
    """Frozen dataclass of the gains (float fields, units in their docstrings; validates
    itself in ``__post_init__``)."""
    default_gains: Callable[[], Any]
    """() -> gains instance: the defaults (``[controller] gains = "defaults"``)."""
    law: Callable
    """``law(structure, t, y, a, ref, c) -> (tau[2], a_dot[n_adaptive], diag: dict)``, SX."""
    description: str = ""
    """One line: what the controller is (shown by compare, docs, errors)."""
    adaptive_blocks: tuple[str, ...] = ()
    """Names of the adaptive parameter blocks, stacked in this order in a."""
    block_size: int | None = None
    """Entries per block; None: the fuzzy system's number of rules."""
    initial_adaptive: Callable | None = None
    """``(structure, c) -> a0`` (SX/DM column); None: zeros."""
    extra_names: tuple[str, ...] = ()
    """Names of entries of c after the gains (e.g. lqr's K and N)."""
    extra_values: Callable | None = None
    """``(controller) -> 1-D array`` of the extra entries (numeric, computed in Python)."""
    used_gains: tuple[str, ...] | None = None
    """The gains the law reads (None: every field).  A scenario on a vehicle other than the
    paper's must give them (unless ``portable_gains``)."""
    portable_gains: bool = False
    """True if the default gains suit any vehicle (lqr's weights: K is designed from the
    nominal model), so none must be given."""
    diagnostics: tuple[str, ...] | None = None
    """The names of the law's ``diag`` columns, in order (checked when the loop is built);
    None: not checked."""
    truth_columns: Callable | None = None
    """``(structure, truth: dict, c) -> dict`` of extra true-value columns (e.g. the
    composite f_s, g_s the corrected controller estimates); None: none."""
    figures: tuple[str, ...] = ("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt",
                                "fig_torques")
    """Figures of a run (ids of FIGURE_IDS), in order."""
    claims: tuple[str, ...] = ("a", "b", "c", "fig5", "fig7")
    """The Section 6 claims (CLAIM_KEYS) that apply; the others are 'not applicable'."""
    deviations: Callable | None = None
    """``(controller) -> list[str]``: deviations from the paper this controller makes
    (claims.md); None: "not the paper's controller"."""
    tuning: str | Callable | None = None
    """None (cannot be tuned), a method of ``wipcas.design.tune`` (TUNING_METHODS) or a
    callable ``(scenario, spec) -> wipcas.design.tune.Design``."""
    tuning_note: str = ""
    """Why the family cannot be tuned (shown by ``wipcas tune``)."""
    firmware: FirmwareSupport | None = None
    """None: ``wipcas codegen`` refuses the controller."""
    paper_trajectory: str = "circle"
    """The reference ``Scenario.paper(variant)`` uses (a TrajectoryKind value)."""
    paper_integrator: str | None = None
    """The integrator ``Scenario.paper(variant)`` uses (None: the SimOptions default)."""

    def __post_init__(self):
        _validate(self)

    # ------------------------------------------------------------------ derived
    @property
    def gain_names(self) -> tuple[str, ...]:
        """Field names of the family's gains dataclass, in order (their part of c)."""
        return tuple(f.name for f in dataclasses.fields(self.gains))

    def param_names(self) -> list[str]:
        """Names of c: nominal parameters, gains, extra entries."""
        return ([f"nominal.{k}" for k in PARAM_NAMES] + list(self.gain_names)
                + list(self.extra_names))

    def required_gains(self) -> tuple[str, ...]:
        """The gains a scenario must give for a vehicle other than the paper's."""
        if self.portable_gains:
            return ()
        return self.gain_names if self.used_gains is None else self.used_gains


def _validate(f: ControllerFamily) -> None:
    """TypeError/ValueError naming the field of a family that is wrong."""
    where = f"ControllerFamily({f.name!r})" if isinstance(f.name, str) else "ControllerFamily"
    if not isinstance(f.name, str) or not _NAME.fullmatch(f.name):
        raise ValueError(f"{where}.name = {f.name!r}: must match [a-z][a-z0-9_]* (at most 40 "
                         "characters): it is the [controller] variant of a scenario file")
    if not (isinstance(f.gains, type) and dataclasses.is_dataclass(f.gains)):
        raise TypeError(f"{where}.gains = {f.gains!r}: must be a dataclass type")
    if not f.gains.__dataclass_params__.frozen:
        raise TypeError(f"{where}.gains = {f.gains.__name__}: must be a frozen dataclass "
                        "(@dataclass(frozen=True))")
    clash = [n for n in f.gain_names if n in RESERVED_KEYS or n in f.extra_names]
    if clash:
        raise ValueError(f"{where}.gains: field names {clash} clash with the [controller] keys "
                         f"{list(RESERVED_KEYS)} or extra_names")
    for name in ("default_gains", "law"):
        if not callable(getattr(f, name)):
            raise TypeError(f"{where}.{name} = {getattr(f, name)!r}: must be callable")
    for name in ("initial_adaptive", "extra_values", "truth_columns", "deviations"):
        v = getattr(f, name)
        if v is not None and not callable(v):
            raise TypeError(f"{where}.{name} = {v!r}: must be callable or None")
    for name in ("adaptive_blocks", "extra_names", "figures", "claims"):
        v = getattr(f, name)
        if not isinstance(v, tuple) or not all(isinstance(s, str) and s for s in v):
            raise TypeError(f"{where}.{name} = {v!r}: must be a tuple of non-empty str")
    if f.block_size is not None and (isinstance(f.block_size, bool)
                                     or not isinstance(f.block_size, int) or f.block_size < 1):
        raise ValueError(f"{where}.block_size = {f.block_size!r}: must be an int >= 1 or None")
    if bool(f.extra_names) != (f.extra_values is not None):
        raise ValueError(f"{where}.extra_values: must be given exactly when extra_names is "
                         f"not empty (extra_names = {f.extra_names!r})")
    if f.used_gains is not None:
        if not isinstance(f.used_gains, tuple):
            raise TypeError(f"{where}.used_gains = {f.used_gains!r}: must be a tuple or None")
        bad = [g for g in f.used_gains if g not in f.gain_names]
        if bad:
            raise ValueError(f"{where}.used_gains: {bad} are not fields of "
                             f"{f.gains.__name__} {list(f.gain_names)}")
    if f.diagnostics is not None and not (isinstance(f.diagnostics, tuple)
                                          and all(isinstance(s, str) for s in f.diagnostics)):
        raise TypeError(f"{where}.diagnostics = {f.diagnostics!r}: must be a tuple of str or None")
    bad = [x for x in f.figures if x not in FIGURE_IDS]
    if bad:
        raise ValueError(f"{where}.figures: {bad} unknown; allowed: {list(FIGURE_IDS)}")
    bad = [x for x in f.claims if x not in CLAIM_KEYS]
    if bad:
        raise ValueError(f"{where}.claims: {bad} unknown; allowed: {list(CLAIM_KEYS)}")
    if not (f.tuning is None or callable(f.tuning) or f.tuning in TUNING_METHODS):
        raise ValueError(f"{where}.tuning = {f.tuning!r}: must be None, a callable or one of "
                         f"{list(TUNING_METHODS)}")
    if f.firmware is not None and not isinstance(f.firmware, FirmwareSupport):
        raise TypeError(f"{where}.firmware = {f.firmware!r}: must be a FirmwareSupport or None")
    for name in ("description", "tuning_note", "paper_trajectory"):
        if not isinstance(getattr(f, name), str):
            raise TypeError(f"{where}.{name} = {getattr(f, name)!r}: must be a str")


# --------------------------------------------------------------------------- the registry
_FAMILIES: dict[str, ControllerFamily] = {}
_state = {"builtins": False, "plugins": False}


def register(family: ControllerFamily, replace: bool = False) -> ControllerFamily:
    """Add ``family`` to the registry (returns it).  A second family of the same name is a
    ValueError unless ``replace``; its defaults must be an instance of its gains class."""
    if not isinstance(family, ControllerFamily):
        raise TypeError(f"register({family!r}): expected a ControllerFamily")
    if family.name not in _builtin_names():
        _ensure_builtins()
    if family.name in _FAMILIES and not replace and _FAMILIES[family.name] is not family:
        raise ValueError(f"register: a controller family named {family.name!r} is already "
                         "registered (pass replace=True to replace it)")
    g = family.default_gains()
    if not isinstance(g, family.gains):
        raise TypeError(f"ControllerFamily({family.name!r}).default_gains() returned "
                        f"{type(g).__name__}, not a {family.gains.__name__}")
    _FAMILIES[family.name] = family
    return family


def unregister(name: str) -> None:
    """Remove a family (tests; built-in families cannot be removed)."""
    if name in _builtin_names():
        raise ValueError(f"unregister({name!r}): a built-in family cannot be removed")
    _FAMILIES.pop(name, None)


class ControllerVariant(Option):
    """The names of the built-in families (``wipcas.control.laws``); a scenario's variant
    is any registered name (:func:`names`)."""

    PRINTED = "printed"
    CORRECTED = "corrected"
    LQR = "lqr"


def _builtin_names() -> tuple[str, ...]:
    return tuple(v.value for v in ControllerVariant)


def _ensure_builtins() -> None:
    if not _state["builtins"]:
        _state["builtins"] = True
        for mod in BUILTIN_MODULES:
            importlib.import_module(mod)


def find(name) -> ControllerFamily | None:
    """The family called ``name`` (after loading the plug-ins once), or None."""
    _ensure_builtins()
    key = getattr(name, "value", name)
    if key not in _FAMILIES and not _state["plugins"]:
        load_plugins()
    return _FAMILIES.get(key)


def get(name, where: str = "controller.variant") -> ControllerFamily:
    """The family called ``name``; ValueError naming ``where`` and the registered names."""
    fam = find(name)
    if fam is None:
        raise ValueError(f"{where} = {getattr(name, 'value', name)!r}: must be one of "
                         f"{list(names())} (registered controller families)")
    return fam


def names() -> tuple[str, ...]:
    """The registered family names, built-ins first, then in order of registration."""
    _ensure_builtins()
    builtin = _builtin_names()
    return builtin + tuple(n for n in _FAMILIES if n not in builtin)


def _import_plugin(module: str, source: str) -> None:
    try:
        importlib.import_module(module)
    except Exception as err:   # any failure of a user's module is one line, exit 2
        msg = " ".join(str(err).split()) or type(err).__name__
        raise PluginError(f"{source}: cannot import controller plug-in module {module!r}: "
                          f"{type(err).__name__}: {msg}") from None


def load_plugins(env: str | None = None) -> list[str]:
    """Import the plug-in modules of ``WIPCAS_PLUGINS`` (or ``env``) and of the entry-point
    group ``wipcas.controllers``; each registers its families when imported.  Returns the
    module names imported.  PluginError (a UsageError: exit 2) naming the module if one fails."""
    _ensure_builtins()
    _state["plugins"] = True
    text = os.environ.get(PLUGINS_ENV, "") if env is None else env
    mods = [m.strip() for m in text.split(",") if m.strip()]
    for m in mods:
        _import_plugin(m, PLUGINS_ENV)
    from importlib.metadata import entry_points
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        _import_plugin(ep.value.split(":")[0], f"entry point {ENTRY_POINT_GROUP}:{ep.name}")
        mods.append(ep.value)
    return mods


# --------------------------------------------------------------------------- structure
@dataclass(frozen=True)
class ControllerStructure:
    """What fixes the graph of the law: the variant (a registered family name), the actuation
    the controller believes and its fuzzy system.  Hashable; everything numeric is in c."""

    variant: str
    actuation: Actuation
    fuzzy: FuzzySystem

    def __post_init__(self):
        object.__setattr__(self, "variant", get(self.variant).name)

    @property
    def family(self) -> ControllerFamily:
        """The registered :class:`ControllerFamily` of the variant."""
        return get(self.variant)

    @property
    def blocks(self) -> tuple[str, ...]:
        """The family's adaptive blocks, in the order of the adaptive state a."""
        return self.family.adaptive_blocks

    @property
    def block_size(self) -> int:
        """Entries per adaptive block: the family's fixed size, else the fuzzy system's rules."""
        n = self.family.block_size
        return self.fuzzy.n_rules if n is None else n

    @property
    def n_adaptive(self) -> int:
        """Length of the adaptive state a: blocks x block size."""
        return len(self.blocks) * self.block_size

    @property
    def n_c(self) -> int:
        """Length of the parameter vector c."""
        return len(self.param_names())

    def param_names(self) -> list[str]:
        """Names of c (:meth:`ControllerFamily.param_names`)."""
        return self.family.param_names()


class _GainsView:
    """The gains of c (SX, MX or DM entries), as attributes named by the gains fields."""

    def __init__(self, names, c, offset):
        for i, name in enumerate(names):
            setattr(self, name, c[offset + i])


def gains_view(structure: ControllerStructure, c):
    """The gains of ``structure``'s family read from c by name: ``gains_view(st, c).k1``."""
    return _GainsView(structure.family.gain_names, c, len(PARAM_NAMES))


def extra_view(structure: ControllerStructure, c):
    """The extra entries of c (after the gains), as a slice of c."""
    off = len(PARAM_NAMES) + len(structure.family.gain_names)
    return c[off:off + len(structure.family.extra_names)]


def gain_names(gains) -> tuple[str, ...]:
    """Field names of a gains dataclass (class or instance), in order."""
    return tuple(f.name for f in dataclasses.fields(gains))


def gains_dict(gains) -> dict[str, float]:
    """{field: value} of a gains dataclass instance, in field order."""
    return {f.name: getattr(gains, f.name) for f in dataclasses.fields(gains)}


def gains_vector(gains) -> np.ndarray:
    """The gains in field order (the part of c after the nominal parameters)."""
    return np.array([getattr(gains, f.name) for f in dataclasses.fields(gains)], dtype=float)
