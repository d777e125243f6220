"""The derivation of Yue et al. (2015), (7)-(18) and (37), in SymPy (``python -m derive``).

Importing the package fixes SymPy's random evaluation points for factorisation
(:mod:`derive.determinism`), so every derivation takes the same steps in every process."""
from derive import determinism as _determinism  # noqa: F401
