"""The built-in controller families, one module per family (each registers itself with
:func:`wipcas.control.registry.register` when imported): ``adaptive_fuzzy`` (the paper's
printed and corrected adaptive fuzzy / sliding-mode controllers) and ``lqr``."""
