"""Controllers: a registered family (``wipcas.control.registry``) bound to its gains,
nominal parameters, fuzzy system, believed actuation and torque limit.

The built-in families (``wipcas.control.laws``) are the paper's adaptive fuzzy /
sliding-mode controllers ``printed`` and ``corrected`` (Yue et al. (2015), Section 5) and
the ``lqr`` baseline; others register with :func:`wipcas.control.registry.register`
(docs/controllers.md).

The law is parameterised (docs/core.md)::

    tau, a_dot, diag = law(structure, t, y, a, ref, c)
    a0 = initial_adaptive(structure, c)

with ``y`` the measured state, ``a`` the adaptive state, ``ref`` the reference vector of
``wipcas.control.trajectory.REF_NAMES`` and ``c = [nominal Params (PARAM_NAMES order), gains
(field order), the family's extra entries]`` (``Controller.param_vector()``).  ``structure``
(variant, believed actuation, fuzzy system) fixes the graph; nothing a user may vary is a
constant in it.  ``Controller.law(t, x, a, ref)`` substitutes the controller's numeric ``c``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from wipcas.model.exported import Actuation
from wipcas.control.fuzzy import FuzzySystem
from wipcas.base import validation
from wipcas.model.params import Params
from wipcas.control import registry
from wipcas.control.registry import ControllerStructure, ControllerVariant, gains_vector
from wipcas.control.laws.adaptive_fuzzy import GAIN_NAMES, Gains, nominal_gains
from wipcas.control.lqr import LqrGains

__all__ = ["Controller", "ControllerStructure", "ControllerVariant", "Gains", "GAIN_NAMES", "LqrGains",
           "gains_class", "default_gains", "law", "initial_adaptive", "nominal_gains"]


def gains_class(variant):
    """The gains dataclass of a variant (``registry.get(variant).gains``)."""
    return registry.get(variant).gains


def default_gains(variant):
    """The default gains of a variant (``registry.get(variant).default_gains()``)."""
    return registry.get(variant).default_gains()


def law(structure: ControllerStructure, t, y, a, ref, c):
    """Torques, adaptive-state derivative and named diagnostics: the law of the structure's
    family.  Returns (tau[2], a_dot[n_adaptive], diag: dict name -> scalar)."""
    return structure.family.law(structure, t, y, a, ref, c)


def initial_adaptive(structure: ControllerStructure, c):
    """Theta-hat(0) as an expression of c (the family's ``initial_adaptive``; zeros if it
    declares none)."""
    fam = structure.family
    if fam.initial_adaptive is None:
        return ca.DM.zeros(structure.n_adaptive, 1)
    return fam.initial_adaptive(structure, c)


@lru_cache(maxsize=None)
def _initial_adaptive_function(structure: ControllerStructure) -> ca.Function:
    c = ca.SX.sym("c", structure.n_c)
    return ca.Function("initial_adaptive", [c], [initial_adaptive(structure, c)], ["c"], ["a0"])


def _torque_limit(value) -> float:
    return validation.positive_or_inf("controller.torque_limit", value,
                                      "must be a number > 0 (N*m per wheel; math.inf for no limit)")


@dataclass(frozen=True)
class Controller:
    """A controller family bound to its gains, nominal parameters (what it believes),
    believed actuation, torque limit and fuzzy system."""

    variant: str
    """The name of a registered family (``wipcas.control.registry.names()``); a
    ControllerVariant is accepted and stored as its name."""
    gains: object
    """An instance of the family's gains dataclass."""
    nominal: Params
    fuzzy: FuzzySystem
    actuation: Actuation = Actuation.WHEEL
    """The actuation the controller believes (its nominal model)."""
    torque_limit: float = math.inf
    """Saturation of each wheel torque, N*m (math.inf: none); applied after the law."""

    def __post_init__(self):
        object.__setattr__(self, "variant", registry.get(self.variant, "controller.variant").name)
        object.__setattr__(self, "actuation", Actuation.parse(self.actuation, "controller.actuation"))
        object.__setattr__(self, "torque_limit", _torque_limit(self.torque_limit))
        want = gains_class(self.variant)
        if not isinstance(self.gains, want):
            raise ValueError(f"controller.gains = {self.gains!r}: the {self.variant} "
                             f"variant expects a {want.__name__}")
        if not isinstance(self.nominal, Params):
            raise ValueError(f"controller.nominal = {self.nominal!r}: expected a Params")

    @classmethod
    def build(cls, variant, nominal: Params, gains=None,
              fuzzy: FuzzySystem | None = None, actuation=Actuation.WHEEL,
              torque_limit: float = math.inf) -> "Controller":
        """A controller of the family ``variant`` with its default gains unless given."""
        variant = registry.get(variant, "controller.variant").name
        return cls(variant, gains or default_gains(variant), nominal,
                   fuzzy or FuzzySystem.section6(2), actuation, torque_limit)

    # ------------------------------------------------------------------ structure and c
    @property
    def family(self) -> registry.ControllerFamily:
        """The registered family of :attr:`variant`."""
        return registry.get(self.variant)

    @cached_property
    def structure(self) -> ControllerStructure:
        """What fixes the graph of the law (variant, believed actuation, fuzzy system); once
        per frozen instance."""
        return ControllerStructure(self.variant, self.actuation, self.fuzzy)

    def param_vector(self) -> np.ndarray:
        """c = [nominal Params (PARAM_NAMES order), gains (their field order), the family's
        extra entries (``extra_values``: for lqr the design matrices K, N computed here from
        the nominal model, ``wipcas.control.lqr.design``)]; a new array each call."""
        return self._c.copy()

    @cached_property
    def _c(self) -> np.ndarray:
        """:meth:`param_vector`, computed once per (frozen) instance, read-only."""
        c = self._param_vector()
        c.flags.writeable = False
        return c

    def _param_vector(self) -> np.ndarray:
        fam = self.family
        parts = [self.nominal.as_vector(), gains_vector(self.gains)]
        if fam.extra_values is not None:
            extra = np.asarray(fam.extra_values(self), dtype=float).ravel()
            if extra.size != len(fam.extra_names):
                raise ValueError(f"controller family {fam.name!r}: extra_values gave {extra.size} "
                                 f"entries, extra_names has {len(fam.extra_names)}")
            parts.append(extra)
        return np.concatenate(parts)

    def param_names(self) -> list[str]:
        """Names of the parameter vector c, in order (``ControllerStructure.param_names``)."""
        return self.structure.param_names()

    # ------------------------------------------------------------------ sizes
    @property
    def blocks(self) -> tuple[str, ...]:
        """The adaptive blocks of the variant (e.g. ``Theta_f_s``), in the order of a."""
        return self.structure.blocks

    @property
    def n_adaptive(self) -> int:
        """Length of the adaptive state a (blocks x block size; 0 for lqr)."""
        return self.structure.n_adaptive

    def adaptive_names(self) -> list[str]:
        """Names of the adaptive state a, ``<block>[<i>]`` in the order of the vector."""
        return [f"{b}[{i}]" for b in self.blocks for i in range(self.structure.block_size)]

    # ------------------------------------------------------------------ numeric conveniences
    def nominal_gains_upright(self) -> dict[str, float]:
        """Nominal g of (16)-(18) at the upright rest state (from the derived model)."""
        g = nominal_gains(self.structure, self.param_vector())
        return {k: float(v) for k, v in g.items()}

    def initial_adaptive(self) -> np.ndarray:
        """Theta-hat(0) (see :func:`initial_adaptive`), numeric; a new array each call."""
        return self._a0.copy()

    @cached_property
    def _a0(self) -> np.ndarray:
        a0 = np.array(_initial_adaptive_function(self.structure)(self._c), dtype=float).ravel()
        a0.flags.writeable = False
        return a0

    def law(self, t, x, a, ref):
        """:func:`law` with this controller's numeric c.

        Returns (tau[2], a_dot[n_adaptive], diag: dict name -> scalar)."""
        return law(self.structure, t, x, a, ref, ca.DM(self.param_vector()))
