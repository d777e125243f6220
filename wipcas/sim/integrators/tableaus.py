"""The embedded Runge-Kutta pairs of the compiled adaptive driver (:mod:`.dopri5`, whose C
:mod:`.dopri5_c` prints each pair's stages from these numbers).

A pair of ``s`` stages ``K[0..s-1]`` advances y by ``b`` and ends with the FSAL stage
``K[s] = f(t + h, y_new)``; its error estimate is ``h * sum_j e[j] K[j]`` over all ``s + 1``
stages, and its dense output ``y(t + x h) = y + h * sum_p x^(p+1) * sum_j dense[j][p] K[j]``.
The step-size controller and the initial step are SciPy's (``scipy/integrate/_ivp/rk.py``,
``common.py``) with the pair's ``error_order``: factor ``0.9 err^(-1/(error_order + 1))``.

* :data:`DP5` -- Dormand-Prince 5(4) (SciPy's ``RK45``: its tableau, and Shampine's
  c6-optimal 4th-order dense output, ``RK45.P``); ``[sim] integrator = "dopri5"``.
* :data:`RK43` -- the classical RK4 (Kutta 1901) with the 3rd-order embedded solution
  ``b_hat = (1/6, 1/3, 1/3, 0, 1/6)`` over its FSAL stage, so the error estimate is
  ``h (K[3] - K[4]) / 6``, and the cubic Hermite dense output of (y, f) at both ends;
  ``[sim] integrator = "rk43"``.  Five evaluations a step against DP5's seven (six with
  FSAL): the cheaper pair where the steps are short anyway -- a run with noise held at
  100 Hz steps onto every sample, 10 ms at most, where DP5's 5th order is far below the
  tolerance (docs/integrators.md measures both).
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction as F


@dataclass(frozen=True)
class Tableau:
    """An embedded explicit Runge-Kutta pair with FSAL error stage (see the module)."""

    name: str
    """The integrator's name in ``[sim] integrator`` (and in messages)."""
    symbol: str
    """The C prefix of the library's entry points (``<symbol>_run``, ``_batch``, ``_sizes``)."""
    c: tuple
    """Nodes of stages 0..s-1 (c[0] = 0)."""
    a: tuple
    """a[k]: the coefficients of K[0..k-1] in stage k (k = 1..s-1); a[0] = ()."""
    b: tuple
    """Weights of K[0..s-1] in y_new."""
    e: tuple
    """Error weights of K[0..s] (b - b_hat, the FSAL stage last)."""
    dense: tuple
    """(s + 1) rows of the dense output's coefficients of x, x^2, ... for each K[j]."""
    error_order: int
    """The order of the error estimate (4 for DP5, 3 for RK43)."""

    def __post_init__(self):
        s = len(self.b)
        if not (len(self.c) == len(self.a) == s and len(self.e) == s + 1
                and len(self.dense) == s + 1
                and all(len(self.a[k]) == k for k in range(s))
                and len({len(row) for row in self.dense}) == 1):
            raise ValueError(f"tableau {self.name}: inconsistent sizes")

    @property
    def stages(self) -> int:
        """s: the stages of a step before the FSAL stage."""
        return len(self.b)

    @property
    def powers(self) -> int:
        """The dense output's degree."""
        return len(self.dense[0])


def _f(rows):
    """Fractions (exact) as floats: each the correctly rounded double of its fraction, as C
    computes ``p.0/q``."""
    if isinstance(rows, (tuple, list)):
        return tuple(_f(r) for r in rows)
    return float(F(rows))


DP5 = Tableau(
    name="dopri5", symbol="wip_dp5",
    c=_f((0, F(1, 5), F(3, 10), F(4, 5), F(8, 9), 1)),
    a=_f(((), (F(1, 5),), (F(3, 40), F(9, 40)), (F(44, 45), F(-56, 15), F(32, 9)),
          (F(19372, 6561), F(-25360, 2187), F(64448, 6561), F(-212, 729)),
          (F(9017, 3168), F(-355, 33), F(46732, 5247), F(49, 176), F(-5103, 18656)))),
    b=_f((F(35, 384), 0, F(500, 1113), F(125, 192), F(-2187, 6784), F(11, 84))),
    e=_f((F(-71, 57600), 0, F(71, 16695), F(-71, 1920), F(17253, 339200), F(-22, 525),
          F(1, 40))),
    dense=_f((
        (1, F(-8048581381, 2820520608), F(8663915743, 2820520608), F(-12715105075, 11282082432)),
        (0, 0, 0, 0),
        (0, F(131558114200, 32700410799), F(-68118460800, 10900136933),
         F(87487479700, 32700410799)),
        (0, F(-1754552775, 470086768), F(14199869525, 1410260304), F(-10690763975, 1880347072)),
        (0, F(127303824393, 49829197408), F(-318862633887, 49829197408),
         F(701980252875, 199316789632)),
        (0, F(-282668133, 205662961), F(2019193451, 616988883), F(-1453857185, 822651844)),
        (0, F(40617522, 29380423), F(-110615467, 29380423), F(69997945, 29380423)))),
    error_order=4)

# the cubic Hermite interpolant of y0, y1 = y0 + h sum b_j K_j, f0 = K[0], f1 = K[4]:
# y(x) = y0 + h (x f0 + x^2 (3 D - 2 f0 - f1) + x^3 (f0 + f1 - 2 D)), D = sum b_j K_j
_B4 = (F(1, 6), F(1, 3), F(1, 3), F(1, 6), 0)
RK43 = Tableau(
    name="rk43", symbol="wip_rk43",
    c=_f((0, F(1, 2), F(1, 2), 1)),
    a=_f(((), (F(1, 2),), (0, F(1, 2)), (0, 0, 1))),
    b=_f(_B4[:4]),
    e=_f((0, 0, 0, F(1, 6), F(-1, 6))),
    dense=_f(tuple((int(j == 0), 3 * _B4[j] - 2 * (j == 0) - (j == 4),
                    (j == 0) + (j == 4) - 2 * _B4[j]) for j in range(5))),
    error_order=3)

#: the pairs by integrator name
BY_NAME = {t.name: t for t in (DP5, RK43)}
