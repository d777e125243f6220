"""One field of the firmware's ``wip_config`` with its range (:class:`Field`): used by
:mod:`wipcas.cgen.config` (the controller's fields) and :mod:`wipcas.cgen.sensing` (the
sensor, estimator and motor fields)."""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Field"]


@dataclass(frozen=True)
class Field:
    """One field of the firmware's ``wip_config`` with its inclusive range [``lo``, ``hi``]
    and ``unit``: the ranges ``wip_init`` checks at run time and ``wipcas codegen`` before writing."""

    name: str
    lo: float
    hi: float
    unit: str

    def check(self, value: float) -> str | None:
        """None if ``lo <= value <= hi`` (inclusive), else the reason."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return f"{self.name} = {value!r}: must be a finite number in [{self.lo:g}, {self.hi:g}] {self.unit}"
        if not self.lo <= value <= self.hi:
            return f"{self.name} = {value!r}: must be in [{self.lo:g}, {self.hi:g}] {self.unit}"
        return None
