"""The fast paths of dopri5's batch (issue 18): each checked against the slow one.

* the vectorised noise breakpoints equal the loop they replace;
* the metrics' reduction the C pass makes (no grid columns written) equals the reduction
  of the full result's columns, and a RunSummary's metrics equal ``compute_metrics``;
* a Monte Carlo chunk's rows (summaries, no columns) equal the rows of single full runs;
* P and X(0) with the batch's per-controller memo equal pack() and initial_state().
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wipcas.sim.closedloop import closed_loop, initial_state, pack, structure_of
from wipcas.sim.integrators import dopri5
from wipcas.sim.metrics import compute_metrics, reduce_columns
from wipcas.sim.run import simulate, simulate_batch
from wipcas.sim.scenario import Initial, Noise, Push, Scenario, SimOptions

DP5 = SimOptions(t_end=3.0, integrator="dopri5")


def paper(sim=DP5, **changes):
    return Scenario.paper("corrected", sim=sim, **changes)


def _loop_breakpoints(sc, tgrid):
    """The loop the vectorised breakpoints replace (wipcas before issue 18's speed work)."""
    if not sc.noise.active:
        return np.empty(0)
    n_out, dt, t_end, rate = len(tgrid) - 1, sc.sim.dt_out, float(tgrid[-1]), sc.noise.rate_hz

    def snap(tb):
        k = int(round(tb / dt))
        return float(tgrid[k]) if 0 <= k <= n_out and abs(tb - k * dt) <= 1e-9 * max(1.0, k) * dt else tb
    out, i = [], 1
    while True:
        tb = snap(i / rate)
        if tb >= t_end:
            break
        out.append(tb)
        i += 1
    return np.array(out)


@pytest.mark.parametrize("rate,t_end,dt", [(100.0, 20.0, 0.01), (37.0, 3.0, 0.01),
                                          (1000.0 / 3, 2.5, 0.005), (50.0, 1.0, 0.02),
                                          (7.0, 0.9, 0.01)])
def test_breakpoints_equal_the_loop(rate, t_end, dt):
    sc = paper(sim=dataclasses.replace(DP5, t_end=t_end, dt_out=dt),
               noise=Noise(theta=0.002, seed=3, rate_hz=rate), push=Push(t=0.5, theta_dot=0.2))
    tg = np.arange(int(round(t_end / dt)) + 1) * dt
    fast = dopri5.breakpoints(sc, tg)
    slow = _loop_breakpoints(sc, tg)
    assert fast.shape == slow.shape and np.array_equal(fast, slow)
    seg = dopri5.segments(sc, tg)
    tp = float(tg[int(round(0.5 / dt))])
    want = np.array(sorted(set(slow.tolist()) | {float(tg[-1]), tp}))
    assert np.array_equal(seg.end, want)
    assert np.count_nonzero(seg.kick) == 1 and seg.kick[list(want).index(tp)] == 0.2


def _red_cases():
    noisy = Noise(theta=0.002, theta_dot=0.01, seed=5, rate_hz=100.0)
    base = paper()
    return {
        "noise_push_saturating": paper(noise=noisy, push=Push(t=1.0, theta_dot=0.4),
                                       controller=dataclasses.replace(base.controller, torque_limit=10.0)),
        "fall": paper(initial=Initial(theta=1.4, theta_dot=3.0)),
        "fall_after_push": paper(sim=dataclasses.replace(DP5, t_end=2.0), push=Push(t=0.5, theta_dot=8.0)),
        "settles": paper(sim=dataclasses.replace(DP5, t_end=20.0, settle_dwell_s=1.0)),
    }


@pytest.mark.parametrize("case", ["noise_push_saturating", "fall", "settles",
                                  pytest.param("fall_after_push", marks=pytest.mark.slow)])
def test_c_reduction_equals_the_columns(case):
    sc = _red_cases()[case]
    full = simulate(sc)
    cl = closed_loop(structure_of(sc))
    light = dopri5.run(cl, [sc], False, 1, outputs=False)[0]
    assert light.X is None and light.D is None
    want = reduce_columns(full)
    assert light.reduction == want
    assert dopri5.run(cl, [sc], False, 1)[0].reduction == want
    s = simulate_batch([sc], summaries=True)[0]
    m, m_full = s.metrics, compute_metrics(full)
    m.pop("wall_time_s"), m_full.pop("wall_time_s")
    assert m == m_full
    assert (s.fell, s.t_fall, s.diverged, s.message) == (full.fell, full.t_fall, full.diverged, full.message)
    if case.startswith("fall"):
        assert m["outcome"] == "fell"
    if case == "noise_push_saturating":
        assert want.n_saturated > 0
    if case == "settles":
        assert m["outcome"] == "settled"


def test_vm_twin_makes_the_same_reduction():
    sc = _red_cases()["noise_push_saturating"]
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=1.5))
    cl = closed_loop(structure_of(sc))
    a = dopri5.run(cl, [sc], False, 1, outputs=False)[0].reduction
    b = dopri5.run_vm(cl, sc).reduction
    assert (a.t_last, a.t_bad, a.settle_from, a.n_saturated) == (b.t_last, b.t_bad, b.settle_from, b.n_saturated)
    for x, y in ((a.max_abs_theta, b.max_abs_theta), (a.peak_tau_l, b.peak_tau_l)):
        assert math.isclose(x, y, rel_tol=1e-9)
    np.testing.assert_allclose(a.final, b.final, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("threads", [1, 2])
def test_summary_batch_equals_single_full_runs(threads):
    rng = np.random.default_rng(11)
    base = paper()
    scs = [dataclasses.replace(base, vehicle=base.vehicle.replace(m_p=3.0 * rng.uniform(0.8, 1.2)),
                               noise=Noise(theta=0.002, seed=i, rate_hz=100.0))
           for i in range(4)]
    scs.append(_red_cases()["fall"])
    got = simulate_batch(scs, workers=threads, summaries=True)
    for s, sc in zip(got, scs):
        full = simulate(sc)
        assert s.reduction == reduce_columns(full)
        m, mf = s.metrics, compute_metrics(full)
        m.pop("wall_time_s"), mf.pop("wall_time_s")
        assert m == mf


@pytest.mark.slow          # ~8 s with a cold compile cache (the circle structure)
def test_mc_rows_equal_rows_of_single_full_runs():
    from wipcas.io.config import load_scenario
    from wipcas.studies.batch import row, run_chunk
    from wipcas.studies.montecarlo import plan, study_spec
    sc = load_scenario("robust")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, integrator="dopri5", t_end=3.0))
    spec = dataclasses.replace(study_spec(sc, 6, 0), torque_limit=5.0)    # some rows saturate
    batch, points = plan(sc, spec)
    rows = run_chunk(batch, points)
    slow = [row(p, simulate(batch.scenario(p))) for p in points]
    assert rows == slow
    assert any(r["n_saturated"] > 0 for r in rows)


def test_batch_inputs_equal_pack_and_initial_state():
    base = paper()
    scs = [dataclasses.replace(base, vehicle=base.vehicle.replace(m_p=m)) for m in (2.5, 3.5)]
    inputs = dopri5._Inputs()
    for sc in scs:
        P, X0 = inputs.P_X0(sc)
        assert np.array_equal(P, pack(sc)) and np.array_equal(X0, initial_state(sc))
    assert len(inputs._memo) == 1
