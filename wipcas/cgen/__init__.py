"""C code generation: everything that writes C, in one place.

::

    ``c_precision``  CasADi CodeGenerator options and the source-to-source rewrite
                     into genuine single precision
    ``writer``       C files with a header block, warning-free entry points, atomic writes
    ``model_c``      C of the model functions derive/ exported (from generated/*.casadi)
    ``firmware``     C of the firmware steps (wipcas.discrete)
    ``c/``           the hand-written firmware API (wip_firmware.c/.h), shipped as package data
    ``FIRMWARE.md``  the firmware guide (package data too; :func:`firmware_guide` finds it)

`make derive` runs ``python -m derive --out generated`` (SymPy -> CasADi, no C)
and then ``python -m wipcas.cgen --generated generated`` (this package).
"""
from __future__ import annotations

from pathlib import Path


def firmware_guide() -> Path:
    """Path of the firmware guide ``FIRMWARE.md`` installed with this package (the API of
    ``wip_firmware.h``, status codes, compile flags, measurements; also the *Firmware*
    page of the documentation)."""
    return Path(__file__).resolve().parent / "FIRMWARE.md"
