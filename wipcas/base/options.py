"""Base class of every option Enum: validated at construction, errors list the valid values."""
from __future__ import annotations

from enum import Enum


class Option(str, Enum):
    """A string-valued option.  ``parse`` accepts a member or its value."""

    @classmethod
    def parse(cls, value, where: str):
        """``value`` as a member of this enum: a member itself, or its string value; else
        ValueError naming ``where`` and the allowed values."""
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"{where} = {value!r}: must be one of {[v.value for v in cls]}") from None
