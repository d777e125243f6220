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
    assert full.kept_reduction() == want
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
    # one controller: its Theta-hat(0) is computed once and handed out read-only
    first = dopri5.controller_inputs(scs[0].controller)
    again = dopri5.controller_inputs(scs[1].controller)
    assert again[1] is first[1] and not first[1].flags.writeable
    assert np.array_equal(again[0], first[0])
    # another controller (other gains) gets its own
    other = dataclasses.replace(base.controller, gains=dataclasses.replace(
        base.controller.gains, **{dataclasses.fields(base.controller.gains)[0].name: 1.2345}))
    c2, a2 = dopri5.controller_inputs(other)
    assert np.array_equal(c2, other.param_vector()) and not np.array_equal(c2, first[0])
    assert np.array_equal(a2, other.initial_adaptive())


def _noise_push_and_fall():
    """Two scenarios that go through every path of the C driver: noise and a push; a fall."""
    sc = paper(noise=Noise(theta=0.003, theta_dot=0.01, seed=5), push=Push(t=0.5, theta_dot=0.4))
    return sc, dataclasses.replace(sc, initial=Initial(theta=1.2), noise=Noise())


def _jobs(cl, case, *engines):
    """The run ``case`` by each of ``engines`` (its job: info and output block)."""
    import ctypes
    jobs = []
    for eng in engines:
        job = dopri5._Job(cl, case, eng, dopri5._Inputs())
        eng.run(ctypes.byref(job.s))
        jobs.append(job)
    return jobs


def _assert_same_bits(cl, cases, one, other):
    """Each case run by the engines ``one`` and ``other``: the same info and rows, byte for byte."""
    for case in cases:
        a, b = _jobs(cl, case, one, other)
        k = int(a.info[dopri5.I_K]) + 1
        assert a.info.tobytes() == b.info.tobytes()
        assert a.block[:, :k].tobytes() == b.block[:, :k].tobytes()
    assert int(a.info[dopri5.I_STOP]) == 1                 # the last case fell


def _engines(reference=None, **build):
    """(loop, the scenarios of :func:`_noise_push_and_fall`, the library as shipped (or
    built with ``reference``), the library built with ``build``), or a skip without a C
    compiler."""
    cases = _noise_push_and_fall()
    cl = closed_loop(structure_of(cases[0]))
    fast = dopri5.engine(cl) if reference is None else dopri5.build_engine(cl, **reference)
    other = dopri5.build_engine(cl, **build)
    if fast is None or other is None:
        pytest.skip("no C compiler")
    return cl, cases, fast, other


#: the library with libm everywhere (the AVX2 copies without libmvec)
LIBM = {"vmath": False}


def test_avx2_clone_equals_the_baseline_build():
    """The library's run is built twice (AVX2 and baseline, picked by the loader): with
    libm in both, both do the same IEEE operations in the same order, so a run is the same
    bit for bit whichever clone this machine gets (noise, a push and a fall, to go through
    every path)."""
    _assert_same_bits(*_engines(LIBM, clones=False))


def _avx2_vector_math():
    if not dopri5.vector_math_available():
        pytest.skip("no glibc libmvec on this machine")
    flags = open("/proc/cpuinfo").read()
    if " avx2" not in flags:
        pytest.skip("no AVX2: the library runs its baseline copies (libm)")


def test_vector_math_run_agrees_with_libms_and_differs_from_it():
    """With libmvec in the AVX2 copies (the default where it exists) a run is not libm's
    bit for bit -- the vector functions round otherwise, up to 4 ulp -- but it is the same
    run: the same ending and step counts within 0.1 %, the fall at the same time (1e-8 s), the
    states within 10 x (atol + rtol |y|) (noise, a push, a fall)."""
    _avx2_vector_math()
    cl, cases, vx, libm = _engines(None, **LIBM)
    differ = False
    for case in cases:
        a, b = _jobs(cl, case, vx, libm)
        assert a.info[dopri5.I_STOP] == b.info[dopri5.I_STOP]
        assert a.info[dopri5.I_K] == b.info[dopri5.I_K]
        assert abs(a.info[dopri5.I_NSTEP] - b.info[dopri5.I_NSTEP]) <= 1e-3 * b.info[dopri5.I_NSTEP]
        if math.isfinite(b.info[dopri5.I_TFALL]):
            assert abs(a.info[dopri5.I_TFALL] - b.info[dopri5.I_TFALL]) < 1e-8
        k = int(a.info[dopri5.I_K]) + 1
        # two roundings of one integration agree to its tolerance (measured: 1e-15 with
        # noise and a push, 2.2 x atol + rtol |y| in the fall, whose steps then differ)
        scale = case.sim.atol + case.sim.rtol * np.abs(b.block[1:8, :k])
        assert (np.abs(a.block[1:8, :k] - b.block[1:8, :k]) <= 10 * scale).all()
        differ |= a.block[:, :k].tobytes() != b.block[:, :k].tobytes()
    assert differ                       # libmvec is in use: some value rounds otherwise


def test_tuned_casadi_c_gives_the_same_numbers_as_casadis_c_as_generated():
    """The library compiles CasADi's C tuned (:func:`dopri5.tuned`): inputs read direct (no
    NULL test: the driver passes all four on every call), fmin and fmax through WIP_FMIN /
    WIP_FMAX, each function body in two clones.  The generated rhs and diag keep no
    NULL-tested read and no libm fmin/fmax, and a run gives the same bits as the library
    built from CasADi's C as generated (noise, a push, a fall)."""
    from wipcas.sim.compiler import generate
    cl, cases, fast, plain = _engines(LIBM, tune=False)
    text = generate([dopri5._cse(cl.rhs_noisy), dopri5._cse(cl.diag)], "probe")
    reads = len(dopri5._INPUT_READ.findall(text))
    assert reads > 200                          # CasADi's form of an input read, as matched
    assert "casadi_fmax(" in text and "return fmax(x, y);" in text    # what tuned() rewrites
    out = dopri5.tuned(text)
    assert "? arg[" not in out and out.count("=arg[") >= reads
    assert "fmax(x, y)" not in out.replace("WIP_FMAX(x, y)", "")
    assert "fmin(x, y)" not in out.replace("WIP_FMIN(x, y)", "")
    assert len(dopri5._CASADI_FUNCTION.findall(text)) == 2 == out.count("static WIP_CLONES int casadi_f")
    _assert_same_bits(cl, cases, fast, plain)


def test_written_out_fmin_fmax_equal_libms_at_special_values():
    """WIP_FMIN / WIP_FMAX (glibc's written out on x86-64) against libm's fmin and fmax, as
    CasADi's C as generated calls them: every pair of -0, +0, +-1, NaN, +-inf, a subnormal
    and ordinary numbers gives the same bits (NaN: any NaN), in both clones."""
    import casadi as ca
    import ctypes
    from wipcas.sim.compiler import compiled_native
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    # one order each (the pairs give both): gcc treats libm's fmin as commutative and
    # would merge fmin(x, y) with fmin(y, x), which differ at (+0, -0)
    f = ca.Function("minmax", [x, y], [ca.vertcat(ca.fmin(x, y), ca.fmax(x, y))])
    probe = """
__attribute__((visibility("default"))) int probe(const double **arg, double **res) {
  casadi_int iw[1]; double w[8];
  return minmax(arg, res, iw, w, 0);
}
"""
    special = [0.0, -0.0, 1.0, -1.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -2.5, 1e300]
    outs = {}
    for key, build in (("libm", {"tune": False}), ("avx2", {}), ("baseline", {"clones": False})):
        lib = compiled_native([f], "minmax_probe", probe, ["probe"], dopri5.library_filter(**build))
        if lib is None:
            pytest.skip("no C compiler")
        got = []
        for a in special:
            for b in special:
                xa, xb, r = np.array([a]), np.array([b]), np.zeros(2)
                args = (ctypes.c_void_p * 2)(xa.ctypes.data, xb.ctypes.data)
                res = (ctypes.c_void_p * 1)(r.ctypes.data)
                lib.probe(args, res)
                got.append(r)
        outs[key] = np.array(got)
    ref = outs["libm"]
    assert np.isnan(ref).sum() > 0 and (np.signbit(ref) & (ref == 0)).sum() > 0
    for key in ("avx2", "baseline"):
        same = (outs[key].view(np.int64) == ref.view(np.int64)) | (np.isnan(outs[key]) & np.isnan(ref))
        assert same.all(), (key, np.argwhere(~same))


def test_diagnostics_four_rows_at_a_time_equal_diag_row_by_row():
    """The grid rows' diagnostics are evaluated four rows at a time by diag's lane-wise
    twin (the rows wait, the metrics take them in order): a run gives the same bits as
    the library that calls CasADi's diag row by row (noise, a push, a fall: rows left
    waiting when the run stops)."""
    cl, cases, fast, rows = _engines(lanes=False)
    assert fast.lanes and not rows.lanes
    assert (int(round(cases[0].sim.t_end / cases[0].sim.dt_out)) + 1) % 4 != 0   # a last, partial four
    _assert_same_bits(cl, cases, fast, rows)


def test_a_twin_the_emitter_refuses_leaves_that_path_scalar(monkeypatch):
    """If the emitter refuses the rhs (an operation it does not print), the library keeps
    diag's twin and runs a batch one run at a time per thread: the same bits as the
    library with both twins, on 1 and 2 threads."""
    from wipcas.sim.integrators import lanes_c
    cases = list(_noise_push_and_fall())
    cases += [dataclasses.replace(cases[0], noise=Noise(theta=0.002, seed=s)) for s in (8, 9)]
    cl = closed_loop(structure_of(cases[0]))
    both = dopri5.engine(cl)
    real = lanes_c.source

    def refuse_rhs(f, name, **kw):
        if f.name() == cl.rhs_noisy.name():
            raise lanes_c.Unsupported("test: not printed")
        return real(f, name, **kw)
    monkeypatch.setattr(lanes_c, "source", refuse_rhs)
    rows_only = dopri5.build_engine(cl)
    if both is None or rows_only is None:
        pytest.skip("no C compiler")
    assert both.batch_lanes and rows_only.lanes and not rows_only.batch_lanes
    for threads in (1, 2):
        out = []
        for eng in (both, rows_only):
            jobs = [dopri5._Job(cl, c, eng, dopri5._Inputs()) for c in cases]
            arr = (dopri5._Run * len(jobs))(*[j.s for j in jobs])
            eng.batch(arr, len(jobs), threads)
            out.append(b"".join(j.info.tobytes() + j.block[:, :int(j.info[dopri5.I_K]) + 1].tobytes()
                                for j in jobs))
        assert out[0] == out[1]


def test_cse_functions_compute_the_same_numbers():
    """The library is generated from the right-hand side and diagnostics with common
    subexpressions merged: fewer operations, every output the same number."""
    sc = paper(noise=Noise(theta=0.003, seed=1))
    cl = closed_loop(structure_of(sc))
    rng = np.random.default_rng(0)
    P = pack(sc)
    X0 = initial_state(sc)
    for f in (cl.rhs_noisy, cl.diag):
        g = dopri5._cse(f)
        assert g.n_instructions() < f.n_instructions()
        for _ in range(5):
            X = X0 + rng.normal(0, 0.3, X0.size)
            n = rng.normal(0, 0.01, 7)
            t = float(rng.uniform(0, 20))
            a, b = np.asarray(f(t, X, P, n)), np.asarray(g(t, X, P, n))
            assert a.tobytes() == b.tobytes()


def test_result_columns_are_separate_arrays():
    """A dopri5 result's columns are views of the run's own output block: no two columns
    and no two results share memory."""
    r1, r2 = simulate(paper()), simulate(paper())
    cols = list(r1.columns.values())
    assert all(not np.shares_memory(a, b) for i, a in enumerate(cols) for b in cols[i + 1:])
    assert all(not np.shares_memory(r1.columns[k], r2.columns[k]) for k in r1.columns)
    assert np.array_equal(r1.states, r2.states)
    with pytest.raises(ValueError, match="read-only"):
        r1.columns["x_e"][-1] = np.nan             # views of the run's read-only block
    with pytest.raises(ValueError):
        r1.columns["x_e"].flags.writeable = True
    assert r1.kept_reduction() is not None
    x_e = r1.columns["x_e"].copy()
    x_e[-1] = np.nan
    r1.columns["x_e"] = x_e                        # the metrics read the columns as they are
    assert r1.kept_reduction() is None
    assert compute_metrics(r1)["outcome"] == "diverged"
    assert compute_metrics(r2)["outcome"] != "diverged"
    r2.columns["extra"] = np.full(r2.t.shape, np.inf)   # a new column counts too
    assert r2.kept_reduction() is None and compute_metrics(r2)["outcome"] == "diverged"


@pytest.mark.parametrize("case", ["noise_push_saturating", "fall", "settles"])
def test_metrics_from_the_kept_reduction_equal_the_columns(case):
    """compute_metrics of a dopri5 result uses the C pass's reduction (kept while the result
    holds its own read-only columns); it equals the reduction of the columns, metric by metric."""
    from wipcas.sim.metrics import metrics_from
    r = simulate(_red_cases()[case])
    kept = r.kept_reduction()
    assert kept is not None and kept == reduce_columns(r)
    assert compute_metrics(r) == metrics_from(r, reduce_columns(r))
    other = simulate(paper(sim=dataclasses.replace(DP5, t_end=1.0)))
    r.scenario = other.scenario                    # another scenario: reduced afresh
    assert r.kept_reduction() is None


def test_first_nonfinite_on_views_of_one_block():
    """The non-finite scan sums views of one block through their base: a bad value in the
    base outside the columns must not count, one inside must."""
    from wipcas.sim.metrics import _maxabs, first_nonfinite
    block = np.random.default_rng(1).random((5, 50))
    t = np.arange(40) * 0.1
    cols = {f"c{i}": block[i, :40] for i in range(5)}
    assert first_nonfinite(t, cols) is None
    block[2, 45] = np.nan                           # in the base, in no column
    assert first_nonfinite(t, cols) is None
    block[3, 17] = np.inf
    block[1, 30] = np.nan
    assert first_nonfinite(t, cols) == t[17]
    assert _maxabs(block[0]) == np.max(block[0])
    assert _maxabs(np.array([1.0, -3.0, np.inf, np.nan])) == 3.0
    assert _maxabs(np.array([np.nan])) is None


def test_batch_segments_shared_only_between_equal_pushes():
    base = paper()
    scs = [base, dataclasses.replace(base, push=Push(t=1.0, theta_dot=0.3)),
           dataclasses.replace(base, push=Push(t=1.5, theta_dot=0.3)),
           dataclasses.replace(base, push=Push(t=1.0, theta_dot=0.3), name="again")]
    inputs = dopri5._Inputs()
    n_out, t, _ = inputs.grid(base.sim)
    segs = [inputs.segments(sc, t) for sc in scs]
    for sc, seg in zip(scs, segs):
        ref = dopri5.segments(sc, t)
        assert all(np.array_equal(getattr(seg, f), getattr(ref, f)) for f in ("end", "kick", "noise"))
    assert segs[3] is segs[1] and segs[2] is not segs[1]
    noisy = dataclasses.replace(base, noise=Noise(theta=0.002, seed=4))
    assert inputs.segments(noisy, t) is not inputs.segments(noisy, t)    # noise: never shared


def test_noisy_segments_share_their_layout_and_keep_their_own_samples():
    """With noise, runs that share the push, the grid and the noise rate share the
    segments' ends, kicks and sample indices (read-only), and each gets its own samples:
    every run equals its segments computed alone; another seed, other samples; another
    rate or push, another layout."""
    base = dataclasses.replace(paper(), noise=Noise(theta=0.002, theta_dot=0.01, seed=4))
    scs = [base, dataclasses.replace(base, noise=dataclasses.replace(base.noise, seed=5)),
           dataclasses.replace(base, noise=dataclasses.replace(base.noise, rate_hz=50.0)),
           dataclasses.replace(base, push=Push(t=1.01, theta_dot=0.3)),
           dataclasses.replace(base, noise=dataclasses.replace(base.noise, seed=6))]
    inputs = dopri5._Inputs()
    n_out, t, _ = inputs.grid(base.sim)
    segs = [inputs.segments(sc, t) for sc in scs]
    for sc, seg in zip(scs, segs):
        ref = dopri5.segments(sc, t)
        for f in ("end", "kick", "noise"):
            a, b = getattr(seg, f), getattr(ref, f)
            assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes(), f
    assert segs[1].end is segs[0].end and segs[4].kick is segs[0].kick
    assert not segs[0].end.flags.writeable and segs[0].noise.flags.writeable
    assert not np.array_equal(segs[1].noise, segs[0].noise)
    assert len(segs[2].end) < len(segs[0].end) and segs[3].end is not segs[0].end
    assert segs[3].kick.sum() == 0.3 and len(inputs._layouts) == 3


def test_shared_inputs_stay_bounded_and_keyed_by_what_they_depend_on(monkeypatch):
    """The process-wide tables (grids, options, segments without noise, layouts of noisy
    segments) hold at most MAX entries each, and every run through them equals the same run
    from empty tables: an entry is found only for an equal grid, equal tolerances, an equal
    push and an equal noise rate (each varied alone below, so a key missing one of them
    would hand a run another run's entry)."""
    shared = dopri5._Inputs()
    monkeypatch.setattr(dopri5._Inputs, "MAX", 3)
    base = paper(sim=dataclasses.replace(DP5, t_end=0.3))
    variants = [base]
    variants += [dataclasses.replace(base, sim=dataclasses.replace(base.sim, rtol=r))
                 for r in (1e-4, 1e-5)]
    variants += [dataclasses.replace(base, push=Push(t=0.1, theta_dot=v)) for v in (0.1, 0.2)]
    variants += [dataclasses.replace(base, sim=dataclasses.replace(base.sim, t_end=te))
                 for te in (0.2, 0.25)]
    noisy = dataclasses.replace(base, noise=Noise(theta=0.002, seed=3))
    variants += [noisy, dataclasses.replace(noisy, noise=dataclasses.replace(noisy.noise, rate_hz=50.0)),
                 dataclasses.replace(noisy, push=Push(t=0.1, theta_dot=0.1))]
    for sc in variants + variants[::-1]:
        monkeypatch.setattr(dopri5, "_SHARED", shared)
        r = simulate(sc)
        assert max(len(shared._grids), len(shared._options), len(shared._segments),
                   len(shared._layouts)) <= 3
        monkeypatch.setattr(dopri5, "_SHARED", dopri5._Inputs())
        ref = simulate(sc)
        assert r.t.tobytes() == ref.t.tobytes() and r.columns.keys() == ref.columns.keys()
        assert all(r.columns[k].tobytes() == v.tobytes() for k, v in ref.columns.items())
    outs = {simulate(sc).columns["theta"].tobytes() for sc in variants}
    assert len(outs) == len(variants)            # the variants do differ


def test_one_segment_fast_path_equals_the_general_path():
    sc = paper()
    tg = np.arange(301) * 0.01
    fast, slow = dopri5.segments(sc, tg), dopri5._segments(sc, tg)
    for f in ("end", "kick", "noise"):
        a, b = getattr(fast, f), getattr(slow, f)
        assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_initial_posture_from_the_cached_start_equals_the_reference():
    import math
    from wipcas.control.trajectory import initial_posture, make_trajectory, start_posture
    for traj in (paper().trajectory, make_trajectory("line", speed=0.7, heading=0.4)):
        ref = traj.reference(0.0)
        x_d, y_d, phi_d = (float(ref[n]) for n in ("x_d", "y_d", "phi_d"))
        phi = phi_d - 0.3
        c, s = math.cos(phi), math.sin(phi)
        want = (x_d - (c * 0.1 - s * -0.2), y_d - (s * 0.1 + c * -0.2), phi)
        assert initial_posture(traj, 0.1, -0.2, 0.3) == want
        assert start_posture(traj, 0.1, -0.2, 0.3) == want      # X(0)'s unchecked twin
    with pytest.raises(ValueError, match="x_e0"):
        initial_posture(traj, math.nan, 0.0, 0.0)                # the checked one still checks
    sc = paper(initial=Initial(x_e=0.1, y_e=-0.2, phi_e=0.3))
    assert tuple(initial_state(sc)[:3]) == initial_posture(sc.trajectory, 0.1, -0.2, 0.3)


_VX_PROBE = """
#ifdef WIP_VX
WIP_VX_TARGET static void probe_vx_(int f, const double *x, double *four, double *one, int n) {
  for (int i = 0; i + 4 <= n; i += 4) {
    wip_vx4 v = {x[i], x[i + 1], x[i + 2], x[i + 3]};
    wip_vx4 r = f == 0 ? wip_vx_sin4(v) : f == 1 ? wip_vx_cos4(v) : f == 2 ? wip_vx_exp4(v)
                                                                  : wip_vx_tanh4(v);
    for (int l = 0; l < 4; l++) four[i + l] = r[l];
  }
  for (int i = 0; i < n; i++)
    one[i] = f == 0 ? wip_vx_sin(x[i]) : f == 1 ? wip_vx_cos(x[i]) : f == 2 ? wip_vx_exp(x[i])
                                                                  : wip_vx_tanh(x[i]);
}
#endif
__attribute__((visibility("default"))) int probe_vx(int f, const double *x, double *four,
                                                    double *one, int n) {
#ifdef WIP_VX
  if (wip_vx_on) { probe_vx_(f, x, four, one, n); return 1; }
#endif
  return 0;
}
"""


def _ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in units in the last place between finite doubles of one sign (ordered ints)."""
    ia, ib = a.view(np.int64), b.view(np.int64)
    ia = np.where(ia < 0, np.int64(-2 ** 63) - ia, ia)
    ib = np.where(ib < 0, np.int64(-2 ** 63) - ib, ib)
    return np.abs(ia - ib)


def test_libmvec_lanes_are_elementwise_and_within_4_ulp():
    """The AVX2 copies' sin, cos, exp, tanh (glibc's libmvec, dopri5_c.PREAMBLE): four
    values in one call give each value's own result of a call with that value alone, bit
    for bit (a single run calls them per value, a batch thread per four runs), at seeded
    random values mixed with -0, +-inf, NaN, huge angles, exp's overflow and subnormal range;
    and each is within glibc's documented 4 ulp of the value rounded from 60 digits
    (mpmath), at 16,000 values."""
    _avx2_vector_math()
    import ctypes
    import casadi as ca
    import mpmath
    from wipcas.sim.compiler import compiled_native
    x = ca.SX.sym("x")
    lib = compiled_native([ca.Function("vx_dummy", [x], [2 * x])], "vx_probe", _VX_PROBE,
                          ["probe_vx"], dopri5.library_filter(vmath=True), ("-lmvec",))
    if lib is None:
        pytest.skip("no C compiler")
    lib.probe_vx.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 3 + [ctypes.c_int]
    rng = np.random.default_rng(27)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 1e-310, 1e300, -1e300,
                        709.78, 710.0, -745.1, -740.0, -708.5, 1e15, 105414350.0, 3e8,
                        np.pi, np.pi / 2, 1e-8, 20.0, -20.0, 0.5, 2.4])
    ranges = {0: (10.0, 1e3, 1e7), 1: (10.0, 1e3, 1e7), 2: (1.0, 50.0, 740.0), 3: (0.5, 5.0, 25.0)}
    for f, (a, b, c) in ranges.items():
        vals = np.concatenate([rng.uniform(-a, a, 6000), rng.uniform(-b, b, 6000),
                               rng.uniform(-c, c, 4000)])
        mixed = vals.copy()
        idx = rng.choice(mixed.size, 2000, replace=False)
        mixed[idx] = rng.choice(special, idx.size)          # special values among the lanes
        for xs in (mixed, vals):
            xs = np.ascontiguousarray(xs)
            four, one = np.full(xs.size, 7.0), np.full(xs.size, 7.0)
            assert lib.probe_vx(f, xs.ctypes.data, four.ctypes.data, one.ctypes.data, xs.size) == 1
            same = (four.view(np.int64) == one.view(np.int64)) | (np.isnan(four) & np.isnan(one))
            assert same.all(), (f, xs[~same][:5])
        fn = (mpmath.sin, mpmath.cos, mpmath.exp, mpmath.tanh)[f]
        with mpmath.workdps(60):
            true = np.array([float(fn(mpmath.mpf(float(v)))) for v in vals])
        ok = np.isfinite(true) & (true != 0)
        worst = _ulps(one[ok], true[ok]).max()
        assert worst <= 4, (f, worst)


def test_grouped_libm_calls_give_the_same_bits_as_one_call_per_value():
    """The AVX2 copy of the scalar rhs and diag evaluates its sin, cos, exp and tanh four
    values per libmvec call (lanes_c.grouped_source: 8 calls per rhs instead of 21): a run
    gives the same bits as the library that calls libmvec once per value (noise, a push,
    a fall)."""
    _avx2_vector_math()
    from wipcas.sim.integrators import lanes_c
    cl, cases, fast, single = _engines(None, group=False)
    text = lanes_c.grouped_source(dopri5._cse(cl.rhs_noisy))
    calls = text.count("=wip_vx_")
    libm = sum(dopri5._cse(cl.rhs_noisy).instruction_id(k) in
               (ca_op("OP_SIN"), ca_op("OP_COS"), ca_op("OP_EXP"), ca_op("OP_TANH"))
               for k in range(dopri5._cse(cl.rhs_noisy).n_instructions()))
    assert 0 < calls < libm / 2, (calls, libm)
    _assert_same_bits(cl, cases, fast, single)


def ca_op(name):
    import casadi as ca
    return getattr(ca, name)


def test_grouped_printer_equals_casadis_c_at_special_values():
    """Every operation lanes_c.grouped_source prints, against CasADi's C of the same
    function (its calls through libmvec one value at a time) in the same library build, at
    every pair of -0, +0, +-1, +-0.5, NaN, +-inf, 1e300 and a subnormal: the same bits (a
    NaN: any NaN)."""
    _avx2_vector_math()
    import casadi as ca
    import ctypes
    from wipcas.sim.compiler import compiled_native
    from wipcas.sim.integrators import lanes_c
    x, y, z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
    outs = [x + y, x - y, x * y, x / y, -x, 2 * x, x * x, 1 / x, ca.fabs(x), ca.sign(x),
            ca.fmin(x, y), ca.fmax(x, y), x < y, x <= y, x == y, x != y, ca.logic_not(x),
            ca.logic_and(x, y), ca.logic_or(x, y), ca.if_else(x < y, z, 0), ca.sqrt(x),
            ca.sin(x), ca.cos(x), ca.sin(y), ca.exp(x), ca.exp(y), ca.tanh(x),
            ca.sin(ca.exp(x) * y), ca.tanh(ca.cos(y) + x), x ** y, x ** 2.5, 3.25 * z]
    f = ca.Function("every_grouped", [x, ca.vertcat(y, z)], [ca.vertcat(*outs)])
    probe = """
__attribute__((visibility("default"))) int probe(const double **arg, double **res) {
  casadi_int iw[1]; double w[64];
  return every_grouped(arg, res, iw, w, 0);
}
"""
    from wipcas.sim.compiler import generate
    text = dopri5.library_filter(vmath=True, grouped={f.name(): lanes_c.grouped_source(f)})(
        generate([f], "probe"))
    assert "static WIP_VX_TARGET int casadi_f0_vx(" in text and "r=wip_vx_sin4(x);" in text
    got = {}
    for key, grouped in (("grouped", {f.name(): lanes_c.grouped_source(f)}), ("per value", None)):
        lib = compiled_native([f], "grouped_probe", probe, ["probe"],
                              dopri5.library_filter(vmath=True, grouped=grouped), ("-lmvec",))
        if lib is None:
            pytest.skip("no C compiler")
        special = [0.0, -0.0, 1.0, -1.0, 0.5, -0.5, np.nan, np.inf, -np.inf, 1e300, 5e-324]
        rows = []
        for a in special:
            for b in special:
                xa, yz, r = np.array([a]), np.array([b, a]), np.zeros(f.nnz_out(0))
                lib.probe((ctypes.c_void_p * 2)(xa.ctypes.data, yz.ctypes.data),
                          (ctypes.c_void_p * 1)(r.ctypes.data))
                rows.append(r)
        got[key] = np.array(rows)
    a, b = got["grouped"], got["per value"]
    same = (a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))
    assert same.all(), np.argwhere(~same)[:10]


def test_vector_copies_define_each_function_three_times_or_refuse():
    """dopri5_c.vector_copies: under WIP_VX a function is NAME_base (as written), NAME_vx
    (AVX2, its sin/cos/exp/tanh through libmvec; a twin's wip_v4_* helpers through
    wip_v4x_*) and NAME calling one of them; without WIP_VX the text as it was.  A name it
    cannot find is an error, never a silent libm copy beside libmvec ones."""
    from wipcas.sim.integrators import dopri5_c
    text = ("static int f(const double** arg, double** res, int mem) {\n"
            "  res[0][0] = exp(arg[0][0]) + sin(arg[0][1]) * casadi_sq(cos(arg[0][2]));\n"
            "  return expm1(arg[0][0]) > 0;\n}\n"
            "WIP_CLONES static void g(const double *const *arg, double *const *res) {\n"
            "  wip_v4 s, c; wip_v4_sincos(x, &s, &c); y = wip_v4_tanh(s) + wip_v4_pow(c, c);\n}\n")
    out = dopri5_c.vector_copies(text, ["f", "g"])
    vx = out[out.index("f_vx("):out.index("static int f(")]
    assert "wip_vx_exp(arg[0][0])" in vx and "wip_vx_sin(" in vx and "wip_vx_cos(" in vx
    assert "expm1(arg" in vx and "casadi_sq(" in vx           # only the four are replaced
    assert "return wip_vx_on ? f_vx(arg, res, mem) : f_base(arg, res, mem);" in out
    g_vx = out[out.index("g_vx("):]
    assert "wip_v4x_sincos(x" in g_vx and "wip_v4x_tanh(s)" in g_vx and "wip_v4_pow(c" in g_vx
    assert "if (wip_vx_on) g_vx(arg, res); else g_base(arg, res);" in out
    assert out.count("#ifdef WIP_VX") == 2 and text.split("\n")[0] in out.split("#else")[1]
    with pytest.raises(RuntimeError, match="no definition of"):
        dopri5_c.vector_copies(text, ["f", "h"])


def test_a_library_that_does_not_link_with_libmvec_is_built_with_libm(monkeypatch, capsys, tmp_path):
    """Where libmvec.so is found but the link fails (another toolchain), the library is
    built again with libm everywhere, without the virtual machine's note: a working engine
    that runs like vmath=False."""
    if not dopri5.vector_math_available():
        pytest.skip("no glibc libmvec on this machine")
    monkeypatch.setenv("WIPCAS_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(dopri5, "LIBMVEC_LINK", ("-lwipcas_no_such_library",))
    cases = _noise_push_and_fall()
    cl = closed_loop(structure_of(cases[0]))
    eng = dopri5.build_engine(cl)
    assert eng is not None
    assert "virtual machine" not in capsys.readouterr().err
    ref = dopri5.build_engine(cl, vmath=False)
    if ref is None:
        pytest.skip("no C compiler")
    _assert_same_bits(cl, cases, eng, ref)
