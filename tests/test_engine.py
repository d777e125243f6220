"""The parameterised, compiled closed loop (issue 8, sections 1 and 2): P layout, compiled
vs virtual machine, fixed step vs a tight cvodes, batch == single, noise, torque limit and
push.  Short runs (2-5 s) on the paper scenario; no timed assertions."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wipcas.sim import compiler
from wipcas.sim.closedloop import layout, pack, structure_of, unpack
from wipcas.sim.run import simulate, simulate_batch
from wipcas.sim.integration import _first_event
from wipcas.model.exported import STATE_NAMES
from wipcas.sim.scenario import Initial, Noise, Push, Scenario, SimOptions

SHORT = SimOptions(t_end=3.0)


def paper(**changes):
    return Scenario.paper("corrected", **{"sim": SHORT, **changes})


def states(r):
    return np.column_stack([r.columns[n] for n in STATE_NAMES])


def assert_same(a, b):
    assert a.message == b.message and a.fell == b.fell and a.t_fall == b.t_fall
    assert set(a.columns) == set(b.columns)
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k], err_msg=k)


# --------------------------------------------------------------------------- P layout
def test_pack_layout_round_trip():
    sc = paper()
    st = structure_of(sc)
    lay = layout(st)
    P = pack(sc)
    assert P.shape == (lay.size,) and len(set(lay.names)) == lay.size
    parts = unpack(st, P)
    np.testing.assert_array_equal(parts["p_true"], sc.vehicle.as_vector())
    np.testing.assert_array_equal(parts["c"], sc.controller.param_vector())
    np.testing.assert_array_equal(parts["k"], sc.trajectory.param_vector())
    assert parts["torque_limit"][0] == np.inf and parts["h"][0] == sc.sim.rk_step
    # one changed field changes exactly its named entry
    other = dataclasses.replace(sc, vehicle=sc.vehicle.replace(m_p=3.3))   # the true vehicle only
    diff = np.flatnonzero(pack(other) != P)
    assert [lay.names[i] for i in diff] == ["vehicle.m_p"]
    with pytest.raises(ValueError, match=f"expected {lay.size} entries"):
        unpack(st, P[:-1])


def test_same_structure_for_different_numbers():
    a = paper()
    b = paper(vehicle=a.vehicle.replace(l=0.8), gains="defaults", actuation="wheel", trajectory=dataclasses.replace(a.trajectory,
                                                                               keys={"radius": 3.0, "omega": -0.4}))
    assert structure_of(a) == structure_of(b)
    assert structure_of(Scenario.paper("printed")) != structure_of(a)


# --------------------------------------------------------------------------- engines agree
@pytest.mark.parametrize("integrator", ["rk", "dopri5"])     # rk's chunks and the default
def test_compiled_equals_virtual_machine(integrator):
    sc = paper(sim=SimOptions(t_end=3.0, integrator=integrator))
    a, b = simulate(sc), simulate(sc, vm=True)
    assert a.message == b.message == "completed"
    for k in a.columns:
        np.testing.assert_allclose(a.columns[k], b.columns[k], rtol=1e-12, atol=1e-12, err_msg=k)


def test_fixed_step_matches_tight_cvodes():
    # rk named explicitly: its 10 ms step and its error (below 1e-8 rad here) are the subject
    sim = dict(t_end=5.0, dt_out=0.01)
    rk = simulate(paper(sim=SimOptions(**sim, integrator="rk")))
    cv = simulate(paper(sim=SimOptions(**sim, integrator="cvodes", rtol=1e-10, atol=1e-12)))
    assert rk.message == cv.message == "completed"
    err = np.max(np.abs(states(rk) - states(cv)), axis=0)
    assert err[STATE_NAMES.index("theta")] < 1e-8, err
    assert np.max(err) < 1e-7, err
    for k in ("tau_l", "tau_r", "x_e", "ghat_s"):
        assert np.max(np.abs(rk.columns[k] - cv.columns[k])) < 1e-6, k
    # a finer fixed step gets closer to the reference (RK4 converges)
    fine = simulate(paper(sim=SimOptions(**sim, integrator="rk", rk_step=0.0025)))
    err_fine = np.max(np.abs(states(fine) - states(cv)))
    assert err_fine < np.max(err) / 10        # (down to the reference's own error)


@pytest.mark.parametrize("integrator", ["rk", "dopri5"])     # rk's mapped batch and the default
def test_batch_equals_single_runs_bit_for_bit(integrator):
    rng = np.random.default_rng(3)
    base = paper(sim=SimOptions(t_end=3.0, integrator=integrator))
    scs = []
    for i in range(5):
        v = base.vehicle.replace(m_p=3.0 * (1 + 0.2 * rng.uniform(-1, 1)),
                                 J_c=base.vehicle.J_c * (1 + 0.2 * rng.uniform(-1, 1)))
        scs.append(dataclasses.replace(base, vehicle=v, noise=Noise(theta=0.002, seed=i),
                                       initial=Initial(theta=float(rng.uniform(-0.3, 0.3)))))
    scs.append(dataclasses.replace(base, initial=Initial(theta=1.4, theta_dot=3.0)))   # falls
    batch = simulate_batch(scs, workers=2)
    assert batch[-1].fell
    for b, sc in zip(batch, scs):
        assert_same(b, simulate(sc))
    # different vehicles really give different runs (the broken benchmark gave one run)
    th = [b.columns["theta"][100] for b in batch[:5]]
    assert len(set(th)) == 5


def test_batch_rejects_mixed_structures_and_grids():
    with pytest.raises(ValueError, match="one structure"):
        simulate_batch([paper(), Scenario.paper("printed", sim=SHORT)])
    with pytest.raises(ValueError, match="sim.t_end"):
        simulate_batch([paper(), paper(sim=SimOptions(t_end=2.0))])


# --------------------------------------------------------------------------- noise
@pytest.mark.parametrize("integrator", ["rk", "cvodes"])
def test_seeded_runs_are_bit_for_bit_reproducible(integrator):
    sc = paper(noise=Noise(theta=0.002, theta_dot=0.01, seed=4),
               sim=SimOptions(t_end=3.0, integrator=integrator), push=Push(t=1.5, theta_dot=0.2))
    a = simulate(sc)
    b = simulate(sc)
    assert_same(a, b)


def test_noise_reproducible_and_seeded():
    nz = Noise(theta=0.002, theta_dot=0.01, seed=11)
    a, b = simulate(paper(noise=nz)), simulate(paper(noise=nz))
    assert_same(a, b)
    c = simulate(paper(noise=dataclasses.replace(nz, seed=12)))
    quiet = simulate(paper())
    assert not np.array_equal(a.columns["theta"], c.columns["theta"])
    assert not np.array_equal(a.columns["theta"], quiet.columns["theta"])
    # only the measurement is disturbed: the initial true state is the same,
    # and the controller's view (posture error from the measured posture) is not noisy here
    np.testing.assert_array_equal(states(a)[0], states(quiet)[0])
    np.testing.assert_allclose(a.columns["x_e"][0], quiet.columns["x_e"][0], rtol=0, atol=0)
    # the effect is small (a working controller) but present
    assert 0 < np.max(np.abs(a.columns["theta"] - quiet.columns["theta"])) < 0.05


def test_noise_is_held_between_samples():
    # noise on theta only, sampled at 20 Hz on a 100 Hz grid: the torque the law computes
    # jumps only at samples, so its difference from the quiet run changes smoothly in between
    nz = Noise(theta=0.05, seed=1, rate_hz=20.0)
    a = simulate(paper(noise=nz, sim=SimOptions(t_end=1.0)))
    assert a.message == "completed"
    from wipcas.sim.integration import noise_samples
    s = noise_samples(paper(noise=nz), 5)
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(s, rng.standard_normal((5, 7)) * np.array(nz.std))
    assert np.all(s[:, [0, 1, 2, 4, 5, 6]] == 0) and np.all(s[:, 3] != 0)


def test_noise_same_model_in_rk_and_cvodes():
    nz = Noise(theta=0.002, theta_dot=0.01, seed=5, rate_hz=50.0)
    sim = dict(t_end=2.0)
    rk = simulate(paper(noise=nz, sim=SimOptions(**sim, integrator="rk", rk_step=0.005)))
    cv = simulate(paper(noise=nz, sim=SimOptions(**sim, integrator="cvodes", rtol=1e-10, atol=1e-12)))
    quiet = simulate(paper(sim=SimOptions(**sim)))
    assert np.max(np.abs(states(rk) - states(cv))) < 1e-6
    assert np.max(np.abs(states(rk) - states(quiet))) > 1e-5


def test_noise_rate_must_fit_the_step():
    rk = SimOptions(t_end=3.0, integrator="rk")              # the rule is rk's (held over steps)
    with pytest.raises(ValueError, match="noise.rate_hz"):
        paper(sim=rk, noise=Noise(theta=0.01, rate_hz=1000.0))        # 1 ms < rk_step 10 ms
    with pytest.raises(ValueError, match="noise.rate_hz"):
        paper(sim=rk, noise=Noise(theta=0.01, rate_hz=30.0))          # 33.3 ms not a multiple of 10 ms
    # dopri5 (the default) steps onto every noise sample: any rate is allowed
    assert paper(noise=Noise(theta=0.01, rate_hz=30.0)).sim.integrator.value == "dopri5"


# --------------------------------------------------------------------------- torque limit, push
@pytest.mark.parametrize("integrator", ["rk", "cvodes"])
def test_torque_limit_respected(integrator):
    free = simulate(paper(sim=SimOptions(t_end=3.0, integrator=integrator)))
    peak = max(np.max(np.abs(free.columns["tau_l"])), np.max(np.abs(free.columns["tau_r"])))
    limit = 0.5 * peak
    sc = paper(sim=SimOptions(t_end=3.0, integrator=integrator),
               controller=dataclasses.replace(free.scenario.controller, torque_limit=limit))
    r = simulate(sc)
    for k in ("tau_l", "tau_r"):
        assert np.max(np.abs(r.columns[k])) <= limit
    assert max(np.max(np.abs(r.columns["tau_l"])), np.max(np.abs(r.columns["tau_r"]))) == limit
    n = min(len(r.t), len(free.t))
    assert not np.allclose(r.columns["theta"][:n], free.columns["theta"][:n])


@pytest.mark.parametrize("integrator", ["rk", "cvodes"])
def test_push_steps_theta_dot(integrator):
    sim = SimOptions(t_end=2.0, integrator=integrator)
    quiet = simulate(paper(sim=sim))
    pushed = simulate(paper(sim=sim, push=Push(t=1.0, theta_dot=0.5)))
    k = int(np.flatnonzero(np.isclose(quiet.t, 1.0))[0])
    # rk: bit for bit before the push; cvodes restarts at the push (a new call), so within
    # its tolerance
    tol = 0.0 if integrator == "rk" else 1e-5
    np.testing.assert_allclose(states(pushed)[:k], states(quiet)[:k], rtol=0, atol=tol)
    jump = pushed.columns["theta_dot"][k] - quiet.columns["theta_dot"][k]
    assert jump == pytest.approx(0.5, abs=1e-12 if integrator == "rk" else 1e-5)
    assert pushed.columns["theta"][k] == pytest.approx(quiet.columns["theta"][k], abs=tol)
    assert abs(pushed.columns["theta"][k + 10] - quiet.columns["theta"][k + 10]) > 1e-3


def test_push_must_be_on_the_grid():
    with pytest.raises(ValueError, match="push.t"):
        paper(push=Push(t=1.005, theta_dot=0.1))
    with pytest.raises(ValueError, match="push.t"):
        paper(push=Push(t=3.0, theta_dot=0.1))


# --------------------------------------------------------------------------- events
def test_fall_on_the_grid_in_both_integrators():
    ini = Initial(theta=1.4, theta_dot=3.0)
    for integ in ("rk", "cvodes"):
        r = simulate(paper(initial=ini, sim=SimOptions(t_end=3.0, integrator=integ)))
        assert r.fell and not r.diverged
        assert abs(r.columns["theta"][-1]) >= np.pi / 2 > abs(r.columns["theta"][-2])
        assert r.t[-2] <= r.t_fall <= r.t[-1]
        assert r.message.startswith(f"fell at t = {r.t_fall:.3f} s")


def test_first_event_locates_falls_and_bad_states():
    t = np.arange(6) * 0.1
    X = np.zeros((6, 7))
    assert _first_event(t, X) is None
    X[4, 3] = 1.6
    assert _first_event(t, X) == ("fell", 4)
    X[2, 0] = np.nan
    assert _first_event(t, X) == ("diverged", 2)
    X[2, 0] = 2e6
    assert _first_event(t, X) == ("diverged", 2)


def test_wall_budget_in_the_fixed_step_loop():
    r = simulate(Scenario.paper("corrected", sim=SimOptions(t_end=20.0, max_wall_s=1e-6,
                                                            integrator="rk")))
    assert r.diverged and "wall-clock budget sim.max_wall_s" in r.message
    assert r.t[-1] < 20.0 and f"stopped at t = {r.t[-1]:.3f} s" in r.message


# --------------------------------------------------------------------------- compiler
def test_without_compiler_the_vm_runs_and_says_so(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv(compiler.ENV_CC, "none")
    monkeypatch.setattr(compiler, "_warned", False)
    import casadi as ca
    x = ca.SX.sym("x")
    assert compiler.compiled([ca.Function("h1core_probe", [x], [2 * x])], "probe") is None
    assert compiler.compiled([ca.Function("h1core_probe", [x], [2 * x])], "probe") is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "virtual machine" in err


def test_compiled_library_is_cached_by_content(monkeypatch, tmp_path):
    monkeypatch.setenv(compiler.ENV_CACHE, str(tmp_path))
    import casadi as ca
    x = ca.SX.sym("x")
    f = ca.Function("h1core_cache_probe", [x], [3 * x])
    lib = compiler.compiled([f], "probe")
    assert float(lib["h1core_cache_probe"](2.0)) == 6.0
    files = list(tmp_path.glob("probe_*.so"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    compiler._loaded.clear()
    compiler.compiled([f], "probe")
    assert files[0].stat().st_mtime_ns == mtime           # loaded, not rebuilt
    g = ca.Function("h1core_cache_probe", [x], [4 * x])   # other content, other key
    assert float(compiler.compiled([g], "probe")["h1core_cache_probe"](2.0)) == 8.0
    assert len(list(tmp_path.glob("probe_*.so"))) == 2


def test_concurrent_threads_give_the_single_run_numbers():
    from concurrent.futures import ThreadPoolExecutor
    base = paper()
    scs = [dataclasses.replace(base, vehicle=base.vehicle.replace(m_p=2.6 + 0.2 * i)) for i in range(4)]
    want = [simulate(sc) for sc in scs]
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(simulate, scs * 2))
    for g, w in zip(got, want * 2):
        assert_same(g, w)
