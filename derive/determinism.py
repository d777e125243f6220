"""Fixed random numbers for SymPy's factorisation (a design note, not an equation).

``sympy.factor`` and ``sympy.cancel`` -- also inside ``simplify`` and ``trigsimp`` --
factor multivariate polynomials over the integers with Wang's algorithm, which draws
random evaluation points from ``sympy.core.random``, a generator the operating system
seeds when SymPy is imported.  The factors are the same whatever the points, but not the
time they take: the (16)-(18) solve of :mod:`derive.subsystems` for both actuations took
7-9 s for 59 of 60 seeds and more than 60 s for one (seed 60: the body-mounted case), and a
test of the suite once sat in it for over 15 minutes.  So every Wang factorisation here
starts from the same seed (:data:`SEED`): each derivation takes the same steps, and about
the same time, in every process, whatever ran before it.  Importing :mod:`derive` sets it
(``derive/__init__.py``).
"""
import sympy.core.random as _random
import sympy.polys.factortools as _factortools

#: the seed of every Wang factorisation's evaluation points
SEED = 2015

_draws = _random._randint


def _seeded_randint(seed=None):
    """``sympy.core.random._randint`` with ``None`` meaning :data:`SEED` (a given seed or
    sequence is passed through)."""
    return _draws(SEED if seed is None else seed)


def fix() -> None:
    """Make SymPy's factorisation deterministic (idempotent)."""
    _factortools._randint = _seeded_randint
    _random.seed(SEED)


fix()
