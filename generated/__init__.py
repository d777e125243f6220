"""The model exported by derive/ (Yue et al. 2015), installed as package data.

Written by `make derive  (python -m derive --out generated)` with SymPy 1.14.0, CasADi 3.8.2.  Do not edit.
wipcas.model loads the *.casadi files from here with importlib.resources; the
repository's generated/ directory is this package (setup.py maps it).
"""
