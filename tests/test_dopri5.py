"""dopri5 (issue 18): the compiled adaptive Dormand-Prince 5(4) against tight cvodes, its
batch against its single runs, its VM twin against it, its library through the compile
cache's integrity path.  The driver's tests that do not depend on the pair run for rk43 too
(the same C with the RK4(3) pair: ``PAIRS``)."""
from __future__ import annotations

import ctypes
import dataclasses
import os

import numpy as np
import pytest

from wipcas.model.exported import STATE_NAMES, Actuation
from wipcas.sim import compiler
from wipcas.sim.closedloop import closed_loop, structure_of
from wipcas.sim.integrators import IntegratorKind, dopri5, options, rk43
from wipcas.sim.run import simulate, simulate_batch
from wipcas.sim.scenario import Initial, Noise, Push, Scenario, SimOptions

DP5 = SimOptions(t_end=4.0, integrator="dopri5")
REF = SimOptions(t_end=4.0, integrator="cvodes", rtol=1e-10, atol=1e-12)
#: the compiled driver's two pairs: the tests below run for both
PAIRS = ["dopri5", "rk43"]
DRIVERS = {"dopri5": dopri5, "rk43": rk43}


def paper(sim=DP5, **changes):
    return Scenario.paper("corrected", sim=sim, **changes)


def with_pair(sc, pair):
    """``sc`` integrated by ``pair`` (dopri5 or rk43)."""
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, integrator=pair))


def theta_err(a, b):
    n = min(len(a.t), len(b.t))
    return float(np.max(np.abs(a.columns["theta"][:n] - b.columns["theta"][:n])))


def assert_same(a, b):
    assert a.message == b.message and a.fell == b.fell and a.t_fall == b.t_fall
    assert set(a.columns) == set(b.columns)
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k], err_msg=k)


def _mismatch():
    base = paper()
    return dataclasses.replace(base, vehicle=base.vehicle.replace(m_p=3.6, J_c=base.vehicle.J_c * 1.2))


CASES = {
    "paper": lambda: paper(),
    "mismatch": _mismatch,
    "noise": lambda: paper(noise=Noise(theta=0.002, theta_dot=0.01, seed=4, rate_hz=50.0)),
    "push": lambda: paper(push=Push(t=1.5, theta_dot=0.4)),
    "body": lambda: paper(actuation=Actuation.BODY),
}


def _ref(sc):
    return simulate(dataclasses.replace(sc, sim=dataclasses.replace(REF, t_end=sc.sim.t_end)))


@pytest.mark.slow
@pytest.mark.parametrize("pair", PAIRS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_dopri5_agrees_with_tight_cvodes(case, pair):
    sc = with_pair(CASES[case](), pair)
    ref, r = _ref(sc), simulate(sc)
    assert r.message == ref.message == "completed"
    # rtol 1e-6, atol 1e-8: the global theta error stays within ~100 atol ...
    assert theta_err(r, ref) < 1e-6
    # ... and shrinks with the tolerance (a wrong tableau or dense output would not)
    tight = simulate(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, rtol=1e-10, atol=1e-12)))
    assert theta_err(tight, ref) < 1e-8 < theta_err(r, ref) * 10
    if case == "push":        # the grid row at the push is the state after the kick
        k = int(round(1.5 / sc.sim.dt_out))
        assert abs(r.columns["theta_dot"][k] - ref.columns["theta_dot"][k]) < 1e-6


@pytest.mark.parametrize("pair", PAIRS)
def test_fall_time_to_a_millisecond(pair):
    sc = paper(sim=dataclasses.replace(DP5, t_end=2.0, integrator=pair),
               initial=Initial(theta=1.3, theta_dot=2.5))
    r = simulate(sc)
    # the reference on a 1 ms grid: its interpolated fall time is accurate to well below 1 ms
    ref = simulate(dataclasses.replace(sc, sim=SimOptions(t_end=2.0, dt_out=0.001, integrator="cvodes",
                                                          rtol=1e-10, atol=1e-12)))
    assert r.fell and ref.fell
    assert abs(r.t_fall - ref.t_fall) < 1e-3
    # the run stops at the first grid row past pi/2, as rk and cvodes
    assert abs(r.columns["theta"][-1]) >= np.pi / 2 > abs(r.columns["theta"][-2])


@pytest.mark.parametrize("pair", PAIRS)
@pytest.mark.parametrize("threads", [1, 2, 4])
def test_batch_equals_single_runs_bit_for_bit(threads, pair):
    """Six runs (noise, pushes, other masses, one falls) on 1, 2, 4 threads: four and
    three runs at a time per thread as lanes of the rhs's lane-wise twin (runs of other
    lengths end and hand their lane to the next run), and on 4 threads (a share of two)
    one run at a time; each equals its single run."""
    rng = np.random.default_rng(7)
    base = paper(sim=dataclasses.replace(DP5, t_end=3.0, integrator=pair))
    scs = []
    for i in range(5):
        v = base.vehicle.replace(m_p=3.0 * (1 + 0.2 * rng.uniform(-1, 1)))
        scs.append(dataclasses.replace(base, vehicle=v, noise=Noise(theta=0.002, seed=i),
                                       push=Push(t=1.0 + 0.1 * i, theta_dot=0.3),
                                       initial=Initial(theta=float(rng.uniform(-0.3, 0.3)))))
    scs.append(dataclasses.replace(base, initial=Initial(theta=1.4, theta_dot=3.0)))   # falls
    batch = simulate_batch(scs, workers=threads)
    assert batch[-1].fell
    for b, sc in zip(batch, scs):
        assert_same(b, simulate(sc))
    assert len({b.columns["theta"][100] for b in batch[:5]}) == 5


def _libm_run(cl, sc, pair="dopri5"):
    """The compiled run of ``sc`` by the library with libm everywhere: the VM twin's own
    (CasADi's VM calls libm; the default library's AVX2 copies call glibc's vector libm where
    it exists, up to 4 ulp off, which a fall amplifies past the twin's bounds:
    test_dopri5_fast holds that run to libm's)."""
    eng = DRIVERS[pair].build_engine(cl, vmath=False)
    if eng is None:
        pytest.skip("no C compiler")
    job = dopri5._Job(cl, sc, eng, dopri5._Inputs())
    eng.run(ctypes.byref(job.s))
    return job.raw(cl, 0.0)


@pytest.mark.parametrize("pair", PAIRS)
@pytest.mark.parametrize("case", ["noise_and_push", pytest.param("fall", marks=pytest.mark.slow)])  # fall: ~50 s
def test_vm_twin_equals_compiled(case, pair):
    sim = dataclasses.replace(DP5, t_end=2.0, integrator=pair)
    if case == "fall":       # a push that topples it: the fall row and time of both drivers
        sc = paper(sim=sim, push=Push(t=0.5, theta_dot=8.0))
    else:
        sc = paper(sim=sim, noise=Noise(theta=0.002, seed=1), push=Push(t=1.0, theta_dot=0.3))
    cl = closed_loop(structure_of(sc))
    a = _libm_run(cl, sc, pair)
    b = DRIVERS[pair].run_vm(cl, sc)
    assert a.ending == b.ending
    if pair == "rk43" and case == "fall":
        # falling, RK4's step rides its stability limit (38,800 steps, 43 rejected): there an
        # accept or reject turns on the last bit, and rounding moved one step (measured)
        assert abs(a.stats["n_steps"] - b.stats["n_steps"]) <= 1e-4 * a.stats["n_steps"]
    else:
        assert a.stats["n_steps"] == b.stats["n_steps"]
    assert (a.ending.stop.value == "fell") == (case == "fall")
    n = a.ending.k + 1
    # one step more or less puts the rows after it one tolerance apart: rk43's fall (rtol
    # 1e-6: 7e-8 measured in the states) is held to that after the first row that differs,
    # which must come after the push (t = 0.5 s: from there on the step rides RK4's
    # stability limit); every other run, and every row before, to rounding
    moved = a.stats["n_steps"] != b.stats["n_steps"]
    split = n
    if moved:
        apart = np.max(np.abs(a.X[:n] - b.X[:n]), axis=1) > 1e-10
        split = int(np.argmax(apart)) if apart.any() else n
        assert split == n or a.t[split] > 0.5
        np.testing.assert_allclose(a.X[split:n], b.X[split:n], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.X[:split], b.X[:split], rtol=0, atol=1e-10)
    # while it falls the controller's signals (1/cos(theta) terms, near-cancelling sums) turn
    # the states' 1e-10 agreement into ~4e-7 in a few diagnostics (measured): a looser bound
    tol = 1e-6 if case == "fall" else 1e-9
    np.testing.assert_allclose(a.D[:split], b.D[:split], rtol=tol, atol=tol)
    if case == "fall":
        assert abs(a.t_fall - b.t_fall) < (1e-6 if moved else 1e-9)


def test_outputs_only_on_the_grid_and_metrics_pass():
    sc = paper(sim=dataclasses.replace(DP5, t_end=2.0))
    r = simulate(sc)
    assert np.array_equal(r.t, np.arange(201) * 0.01)
    cl = closed_loop(structure_of(sc))
    raw = dopri5.run(cl, [sc], False, 1)[0]
    # the running metrics of the C pass are those of the recorded columns
    assert raw.stats["max_abs_theta"] == np.max(np.abs(r.columns["theta"]))
    assert raw.stats["peak_tau_l"] == np.max(np.abs(r.columns["tau_l"]))
    assert 0 < raw.stats["n_steps"] < 200          # adaptive: fewer steps than grid points


def test_options_validated_through_the_registry():
    assert options(DP5) == dopri5.Options(1e-6, 1e-8, 100000)
    assert DP5.integrator is IntegratorKind.DOPRI5
    with pytest.raises(ValueError, match=r"sim.integrator = 'rk45': must be one of \['rk', 'cvodes', 'dopri5', 'rk43'\]"):
        SimOptions(integrator="rk45")
    with pytest.raises(ValueError, match=r"sim.rtol = 1e-15: must be from 1e-13 to 0.001"):
        dopri5.Options(rtol=1e-15)
    with pytest.raises(ValueError, match=r"sim.max_steps = 0"):
        dopri5.Options(max_steps=0)
    assert options(dataclasses.replace(DP5, integrator="rk43")) == rk43.Options(1e-6, 1e-8, 100000)
    with pytest.raises(ValueError, match=r"sim.atol = 1.0: must be from .* \(rk43 tolerance\)"):
        rk43.Options(atol=1.0)


@pytest.mark.parametrize("pair", PAIRS)
def test_max_steps_and_budget_end_the_run(pair):
    sc = paper(sim=SimOptions(t_end=2.0, integrator=pair, max_steps=1, rtol=1e-12, atol=1e-14))
    r = simulate(sc)
    assert r.diverged and f"{pair} failed" in r.message and "max_steps" in r.message
    assert r.metrics["outcome"] == "diverged"


def test_corrupted_dopri5_library_is_rebuilt(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(compiler.ENV_CACHE, str(tmp_path))
    monkeypatch.delenv(compiler.ENV_CC, raising=False)
    monkeypatch.setattr(compiler, "_loaded", {})
    sc = paper(sim=dataclasses.replace(DP5, t_end=1.0))
    cl = closed_loop(structure_of(sc))
    want = dopri5.run(cl, [sc], False, 1)[0]     # the loop's engine, from the default cache
    fresh = dopri5.build_engine(cl)
    libs = list(tmp_path.glob("*_dp5_*.so"))
    assert fresh is not None and len(libs) == 1
    # a damaged entry, put in place by a rename: this process still maps the old file, and
    # writing into a mapped library's pages would crash it (SIGBUS) on its next use
    bad = tmp_path / "damaged.tmp"
    bad.write_bytes(b"\0" * 100)
    os.replace(bad, libs[0])
    monkeypatch.setattr(compiler, "_loaded", {})
    again = dopri5.build_engine(cl)
    assert "removed, rebuilding it" in capsys.readouterr().err
    assert again is not None and libs[0].stat().st_size > 100
    cl._engines["dopri5"] = again
    try:
        got = dopri5.run(cl, [sc], False, 1)[0]
    finally:
        cl.clear()
    np.testing.assert_array_equal(got.X, want.X)


def test_states_recorded_in_state_order():
    r = simulate(paper(sim=dataclasses.replace(DP5, t_end=1.0)))
    assert r.states.shape == (101, len(STATE_NAMES))


@pytest.mark.slow          # compiles the sequence loop's dopri5 library once (cached afterwards)
def test_a_step_grown_at_rest_that_overshoots_is_rejected_not_a_divergence():
    """Issue 18 (default switch): from rest on a ``sequence`` reference that stands still, the
    error estimate is exactly 0 and the step grows tenfold per step (SciPy's rule): 1e-6 s,
    ..., 1 s, then a 10 s trial step from t = 1.11 s over the start of the drive, whose state
    is far above the divergence limit.  Before, that trial ended the run as diverged at
    1.12 s (measured; rk and cvodes complete the drive).  Now it is rejected like an infinite
    error (SciPy's RK45 rejects a norm of inf with the smallest factor, 0.2), and the run
    completes, compiled and on the VM twin alike (same steps)."""
    from wipcas.control.trajectory import make_trajectory
    tr = make_trajectory("sequence", blend=1.0, heading=0.0, segments=[
        {"kind": "stop", "duration": 2.0}, {"kind": "line", "length": 3.0, "speed": 0.5}])
    sc = Scenario.paper("corrected", trajectory=tr,
                        initial=Initial(x_e=0.0, y_e=0.0, phi_e=0.0, theta=0.0),
                        sim=SimOptions(t_end=12.0, integrator="dopri5"))
    cl = closed_loop(structure_of(sc))
    a = _libm_run(cl, sc)
    b = dopri5.run_vm(cl, sc)
    assert a.ending.stop.value == "completed" and a.ending == b.ending
    assert a.stats["n_steps"] == b.stats["n_steps"] and a.stats["n_rejected"] >= 1
    np.testing.assert_allclose(a.X, b.X, rtol=0, atol=1e-10)
    assert np.all(np.isfinite(a.X)) and 0 < np.max(np.abs(a.X[:, 3])) < 0.2   # it did drive


def test_a_state_that_stays_not_finite_is_still_diverged():
    """The rejection above gives up below the smallest step: noise of std 1e308 makes every
    trial state inf (the scale overflows), and the run is diverged at t = 0 as before."""
    sc = paper(sim=dataclasses.replace(DP5, t_end=1.0), noise=Noise(theta=1e308, seed=1))
    r = simulate(sc)
    assert r.diverged and r.metrics["outcome"] == "diverged", r.message
    assert "not finite" in r.message and r.t[-1] == 0.0


def test_rk43_without_a_compiler_runs_its_vm_twin(monkeypatch, capsys):
    """No C compiler: rk43 runs the same algorithm on CasADi's VM (said once), and agrees
    with the compiled run to rounding (libmvec against libm, over a noisy second)."""
    sc = paper(sim=dataclasses.replace(DP5, t_end=1.0, integrator="rk43"),
               noise=Noise(theta=0.002, theta_dot=0.01, seed=2))
    want = simulate(sc)
    cl = closed_loop(structure_of(sc))
    monkeypatch.setenv(compiler.ENV_CC, "none")
    monkeypatch.setattr(compiler, "_warned", False)
    monkeypatch.setattr(compiler, "_loaded", {})
    compiled_raw = rk43.run(cl, [sc], False, 1)[0]
    saved = dict(cl._engines)
    cl._engines.clear()
    try:
        got = simulate(sc)
        vm_raw = rk43.run(cl, [sc], False, 1)[0]
    finally:
        cl._engines.clear()
        cl._engines.update(saved)
    assert "virtual machine" in capsys.readouterr().err
    assert got.message == want.message == "completed"
    np.testing.assert_allclose(got.columns["theta"], want.columns["theta"], rtol=0, atol=1e-9)
    # the same pair, step for step (dopri5's tableau would take other steps and evaluations)
    assert vm_raw.stats["n_steps"] == compiled_raw.stats["n_steps"]
    assert vm_raw.stats["n_rhs"] == compiled_raw.stats["n_rhs"]
    other = dopri5.run(cl, [with_pair(sc, "dopri5")], False, 1)[0]
    assert other.stats["n_rhs"] != vm_raw.stats["n_rhs"]
