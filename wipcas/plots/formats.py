"""The figure formats and resolution of wipcas's figures, without importing matplotlib (the
command line's parser reads them; importing matplotlib takes about 1 s)."""
from __future__ import annotations

#: dots per inch of the raster figures
DPI = 200
#: the formats ``--format`` accepts
FORMATS = ("png", "svg", "pdf")
