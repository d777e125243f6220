"""Issue 20, part A: the statements of docs/faithfulness.md, as runs."""
from dataclasses import replace

import pytest

from wipcas.control.controllers import Gains
from wipcas.sim.run import simulate
from wipcas.sim.scenario import IntegratorKind, Scenario


def _run(c, lambda3, t_end=25.0):
    g = replace(Gains.corrected(), c=c, lambda3=lambda3)
    sc = Scenario.paper("corrected", gains=g)
    sc = replace(sc, sim=replace(sc.sim, integrator=IntegratorKind.RK, t_end=t_end))
    return simulate(sc).metrics


def test_corrected_with_c_2_and_lambda3_2_falls_near_10_6_s():
    """A3: c = lambda3 = 2 does not 'settle after about 18 s': it falls at 10.6 s."""
    m = _run(2.0, 2.0)
    assert m["outcome"] == "fell", m["message"]
    assert m["t_fall"] == pytest.approx(10.6, abs=0.05)


def test_corrected_with_c_2_and_lambda3_1_settles_near_18_3_s():
    m = _run(2.0, 1.0)
    assert m["outcome"] == "settled", m["message"]
    assert m["settle_time_s"] == pytest.approx(18.34, abs=0.05)


def test_corrected_default_gains_settle_near_9_s():
    m = _run(3.0, 2.0)
    assert m["outcome"] == "settled", m["message"]
    assert m["settle_time_s"] == pytest.approx(8.99, abs=0.05)
