"""The embedded pairs of the compiled driver (wipcas.sim.integrators.tableaus): Butcher's order
conditions, in closed form, for each solution, the error estimate and the dense output."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from wipcas.sim.integrators import dopri5_c
from wipcas.sim.integrators.tableaus import BY_NAME, DP5, RK43, Tableau


def trees(order: int) -> list:
    """The rooted trees with ``order`` nodes, each a sorted tuple of its subtrees."""
    if order == 1:
        return [()]
    out = set()
    # the root's subtrees: a multiset of trees whose sizes sum to order - 1
    def forests(n, smallest):
        if n == 0:
            yield ()
            return
        for size in range(smallest, n + 1):
            for t in trees(size):
                for rest in forests(n - size, size):
                    yield tuple(sorted((t,) + rest))
    for f in forests(order - 1, 1):
        out.add(f)
    return sorted(out)


def size(t) -> int:
    return 1 + sum(size(c) for c in t)


def gamma(t) -> int:
    return size(t) * math.prod(gamma(c) for c in t)


def phi(t, a: np.ndarray) -> np.ndarray:
    """Elementary weights of tree t at every stage of the matrix ``a``."""
    out = np.ones(len(a))
    for c in t:
        out = out * (a @ phi(c, a))
    return out


def full(tab: Tableau):
    """(a, b, b_hat) over the s + 1 stages (the FSAL stage: a row b, node 1)."""
    s = tab.stages
    a = np.zeros((s + 1, s + 1))
    for k in range(1, s):
        a[k, :k] = tab.a[k]
    a[s, :s] = tab.b
    b = np.append(tab.b, 0.0)
    return a, b, b - np.array(tab.e)


def order_of(weights, a, up_to=6) -> int:
    """The highest p with sum w phi(t) = 1/gamma(t) for every tree of at most p nodes."""
    for p in range(1, up_to + 1):
        if any(abs(weights @ phi(t, a) - 1 / gamma(t)) > 1e-13 for t in trees(p)):
            return p - 1
    return up_to


def test_tree_counts():
    # the number of rooted trees of 1..6 nodes (OEIS A000081): the conditions are all there
    assert [len(trees(n)) for n in range(1, 7)] == [1, 1, 2, 4, 9, 20]


@pytest.mark.parametrize("tab,orders", [(DP5, (5, 4)), (RK43, (4, 3))], ids=["DP5", "RK43"])
def test_solution_and_estimate_orders(tab, orders):
    a, b, b_hat = full(tab)
    # the nodes are the rows' sums (every condition above assumes it)
    np.testing.assert_allclose(a.sum(axis=1)[:tab.stages], tab.c, atol=1e-15)
    assert (order_of(b, a), order_of(b_hat, a)) == orders
    assert tab.error_order == orders[1]


@pytest.mark.parametrize("tab,order", [(DP5, 4), (RK43, 3)], ids=["DP5", "RK43"])
def test_dense_output_order_and_ends(tab, order):
    a, b, _ = full(tab)
    P = np.array(tab.dense)
    # at x = 1 the step's solution, with slope f at x = 0
    np.testing.assert_allclose(P.sum(axis=1), b, atol=1e-14)
    np.testing.assert_allclose(P[:, 0], np.eye(len(b))[0], atol=0)
    for x in (0.2, 0.5, 0.9):
        w = P @ (x ** np.arange(1, tab.powers + 1))      # the weights of y(t + x h)
        ok = [all(abs(w @ phi(t, a) - x ** size(t) / gamma(t)) < 1e-13 for t in trees(p))
              for p in range(1, order + 2)]
        assert ok == [True] * order + [False]            # exactly this order
    if tab is RK43:           # Hermite: the slope at x = 1 is the FSAL stage's
        slope = P @ np.arange(1, tab.powers + 1)
        np.testing.assert_allclose(slope, np.eye(len(b))[-1], atol=1e-15)


def test_registry_names_and_printed_constants():
    assert BY_NAME == {"dopri5": DP5, "rk43": RK43}
    text = dopri5_c.tableau_source(RK43)
    # zero coefficients are left out of the sums, every constant is the tableau's double
    assert text["@ERR_SUM@"] == "E4 * K[3][i] + E5 * K[4][i]"
    assert "static const double B1 = 0.16666666666666666, B2 = 0.3333333333333333" in text["@TABLEAU@"]
    assert text["@PC_STAGES@"] == "PC_S2, PC_S3, PC_S4, PC_S5"
    for tab in (DP5, RK43):
        src = dopri5_c.source("f", "g", 9, 3, tableau=tab)
        assert "@" not in src.replace("@param", "")
        assert f"int {tab.symbol}_run(" in src and f"int {tab.symbol}_batch(" in src


def test_inconsistent_tableau_is_refused():
    with pytest.raises(ValueError, match="tableau bad: inconsistent sizes"):
        Tableau("bad", "wip_bad", c=(0.0,), a=((),), b=(1.0,), e=(0.0,), dense=((1.0,), (0.0,)),
                error_order=1)


def test_rk43_local_error_shrinks_as_h_to_the_fifth():
    """The pair on y' = -y + sin(t) from y(0) = 1: the step's local error falls 2^5-fold per
    halving (4th order), the estimate's 2^4-fold (3rd order)."""
    def step(h):
        f = lambda t, y: -y + math.sin(t)
        K = []
        for k in range(RK43.stages):
            y = 1.0 + h * sum(c * K[j] for j, c in enumerate(RK43.a[k]))
            K.append(f(RK43.c[k] * h, y))
        y1 = 1.0 + h * sum(bj * kj for bj, kj in zip(RK43.b, K))
        K.append(f(h, y1))
        exact = 1.5 * math.exp(-h) + 0.5 * (math.sin(h) - math.cos(h))
        return abs(y1 - exact), abs(h * sum(e * kj for e, kj in zip(RK43.e, K)))
    errs = [step(0.1 / 2 ** i) for i in range(3)]
    for (e0, est0), (e1, est1) in itertools.pairwise(errs):
        assert 26 < e0 / e1 < 38 and 12 < est0 / est1 < 20
