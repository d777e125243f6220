"""The ``rk`` library (wipcas.sim.integrators.rk_c): the closed loop's RK4 step called step
after step in C.  It gives the CasADi chunks' numbers bit for bit (noise, a push, falls, two
steps per output interval, a divergence); a batch run equals its single run bit for bit on
1, 2 and 4 threads; ``simulate`` uses it, ``vm=True`` the chunks (the same numbers)."""
from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from wipcas.sim.closedloop import closed_loop, structure_of
from wipcas.sim.integrators import dopri5, rk
from wipcas.sim.outcome import Stop
from wipcas.sim.run import simulate, simulate_batch
from wipcas.sim.scenario import Initial, Noise, Push, Scenario, SimOptions

RK = SimOptions(t_end=3.0, integrator="rk")


def paper(sim=RK, variant="corrected", **changes):
    return Scenario.paper(variant, sim=sim, **changes)


def _cases():
    noisy = paper(noise=Noise(theta=0.003, theta_dot=0.01, seed=5), push=Push(t=0.5, theta_dot=0.4))
    return [
        paper(),
        noisy,
        paper(variant="printed", sim=dataclasses.replace(RK, t_end=2.0)),      # falls at 1.13 s
        dataclasses.replace(noisy, sim=dataclasses.replace(RK, rk_step=0.005)),  # 2 steps per row
        paper(initial=Initial(theta=1.2)),                                      # falls at once
    ]


def _engine(sc=None):
    """(closed loop, rk library) of ``sc``'s structure (default: the corrected paper loop)."""
    cl = closed_loop(structure_of(sc or _cases()[0]))
    eng = rk.engine(cl)
    if eng is None:
        pytest.skip("no C compiler")
    return cl, eng


def _rows(raw):
    k = raw.ending.k
    return raw.X[:k + 1], raw.D[:k + 1]


def _same(a, b):
    assert a.ending.stop is b.ending.stop and a.ending.k == b.ending.k, (a.ending, b.ending)
    (xa, da), (xb, db) = _rows(a), _rows(b)
    assert xa.tobytes() == xb.tobytes() and da.tobytes() == db.tobytes()


def test_libm_library_equals_the_casadi_chunks_bit_for_bit():
    stops = set()
    for sc in _cases():
        cl, eng = _engine(sc)
        a = rk.run_compiled(cl, eng, [sc], 1)[0]
        b = rk._run_fixed(cl, [sc], False, 1)[0]
        _same(a, b)
        stops.add(a.ending.stop)
    assert stops == {Stop.COMPLETED, Stop.FELL}          # both endings went through
    far = paper(initial=Initial(theta_dot=1e160))      # a state above the divergence limit
    cl, eng = _engine(far)
    a, b = rk.run_compiled(cl, eng, [far], 1)[0], rk._run_fixed(cl, [far], False, 1)[0]
    assert a.ending.stop is Stop.DIVERGED and a.ending.k == b.ending.k == 1
    _same(a, b)


@pytest.mark.parametrize("threads", [1, 2, 4])
def test_a_batch_run_equals_its_single_run(threads):
    """Four runs per thread through the step's twin, a lane taking the next run when its
    run ends (the falls end early), idle lanes at the end: each run is its single run."""
    cl, eng = _engine()
    assert eng.lanes
    base = [sc for sc in _cases() if sc.controller == _cases()[0].controller
            and sc.sim.rk_step == RK.rk_step]                   # one structure, one grid
    scs = [dataclasses.replace(sc, noise=dataclasses.replace(sc.noise, seed=i)) if sc.noise.active
           else sc for i, sc in enumerate(base * 4)]
    assert len(base) == 3 and any(sc.initial.theta > 1 for sc in base)   # a fall among them
    batch = rk.run_compiled(cl, eng, scs, threads)
    for sc, a in zip(scs, batch):
        _same(a, rk.run_compiled(cl, eng, [sc], 1)[0])


def test_simulate_runs_the_library_and_vm_the_chunks():
    sc = _cases()[1]
    cl = closed_loop(structure_of(sc))
    eng = rk.engine(cl)
    if eng is None:
        pytest.skip("no C compiler")
    r, v = simulate(sc), simulate(sc, vm=True)
    lib = rk.run_compiled(cl, eng, [sc], 1)[0]
    assert r.columns["theta"].tobytes() == lib.X[:, 3].tobytes()
    assert r.columns["theta"].tobytes() == v.columns["theta"].tobytes()
    rows = simulate_batch([sc, sc], workers=2, summaries=True)
    strip = [{k: v for k, v in r.metrics.items() if k != "wall_time_s"} for r in rows]
    assert strip[0] == strip[1] and rows[0].metrics["outcome"] == "completed"


def test_the_wall_clock_budget_ends_a_run():
    cl, eng = _engine()
    sc = paper(sim=dataclasses.replace(RK, t_end=20.0, max_wall_s=1e-4))
    a = rk.run_compiled(cl, eng, [sc], 1)[0]
    assert a.ending.stop is Stop.BUDGET and 0 <= a.ending.k < 2000


def test_a_run_without_work_memory_is_an_error_never_a_result():
    """The libraries mark a run whose work memory could not be allocated (info[0] = -1);
    the caller raises MemoryError naming the scenario instead of reading its rows."""
    cl, eng = _engine()

    class NoMemory:
        def wip_rk_run(self, p):
            (ctypes.c_double * 2).from_address(p._obj.info)[0] = -1.0
            return -1

    fake = rk.Engine.__new__(rk.Engine)
    fake.lib, fake.lanes = NoMemory(), True
    with pytest.raises(MemoryError, match="scenario 'paper_corrected'.*rk library"):
        rk.run_compiled(cl, fake, [_cases()[0]], 1)
    sc = dataclasses.replace(_cases()[0], sim=dataclasses.replace(RK, integrator="dopri5"))
    dcl = closed_loop(structure_of(sc))
    info = np.zeros(dopri5.I_N)
    info[dopri5.I_STOP] = -1
    t = np.arange(3) * 0.01
    with pytest.raises(MemoryError, match="dopri5 library"):
        dopri5.raw_run(dcl, sc, t, np.zeros((3, 7)), np.zeros((3, dcl.n_diag)), info, 0.0)
