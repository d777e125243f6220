"""C initialisers of NumPy arrays for the embedded checks' generated headers (gen_ref.py,
gen_sensors.py): ``static const <ctype> name[d0][d1] = {...};``, doubles with 17
significant digits (they read back exactly), integer types as integers."""
from __future__ import annotations

import numpy as np


def c_array(name: str, values, ctype: str = "double") -> str:
    """The declaration of a 1-D (one line) or 2-D (one row per line) array."""
    v = np.asarray(values)
    fmt = (lambda x: f"{float(x):.17g}") if ctype == "double" else (lambda x: str(int(x)))
    dims = "".join(f"[{d}]" for d in v.shape)
    if v.ndim == 1:
        return f"static const {ctype} {name}{dims} = {{" + ", ".join(map(fmt, v)) + "};\n"
    rows = ",\n    ".join("{" + ", ".join(map(fmt, row)) + "}" for row in v)
    return f"static const {ctype} {name}{dims} = {{\n    {rows}}};\n"
