"""derive/ fixes the random evaluation points of SymPy's factorisation
(:mod:`derive.determinism`): whatever state SymPy's generator is in when a derivation runs,
Wang's algorithm draws the same points (SymPy's generator seeded to 60 before the body
actuation's (16)-(18) solve made it take over a minute where other seeds took seconds)."""
from __future__ import annotations

import sympy.core.random as sympy_random
import sympy.polys.factortools as factortools

import derive  # noqa: F401  (importing the package fixes the points)
from derive import determinism


def _first_draws(prior_seed: int, burn: int) -> list[int]:
    sympy_random.seed(prior_seed)
    for _ in range(burn):
        sympy_random.rng.random()
    randint = factortools._randint()            # what dmp_zz_wang asks for (seed None)
    return [randint(-10**6, 10**6) for _ in range(8)]


def test_wang_draws_the_same_points_whatever_ran_before():
    first = _first_draws(60, 0)
    assert _first_draws(1, 17) == first == _first_draws(60, 60)
    sympy_random.seed(determinism.SEED)
    assert first == [sympy_random.rng.randint(-10**6, 10**6) for _ in range(8)]


def test_a_given_seed_or_sequence_still_passes_through():
    assert factortools._randint([5, 4, 3])(0, 9) == 5       # a sequence: taken in its order
    a = factortools._randint(7)(0, 10**9)
    assert a == factortools._randint(7)(0, 10**9)
    assert a != factortools._randint(8)(0, 10**9)
