"""Monte Carlo: Wilson interval, sampling (pure in (seed, run), independent of chunking),
the distributions, the [montecarlo] spec, the batch rows, and export/replay."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from wipcas.studies.backends import LocalBackend, chunks
from wipcas.studies.batch import Batch, run_chunk
from wipcas.studies.spec import Distribution, MonteCarloSpec
from wipcas.studies.stats import summarise, wilson_interval
from wipcas.studies.montecarlo import export_scenario, plan, run_points, study_spec
from wipcas.studies.sampling import apply_point, intervals, sample_point, sample_points
from wipcas.sim.scenario import Scenario

VARY = (("m_p", 0.2), ("l", 0.2), ("J_c", 0.2))


def short(sc: Scenario, t_end=2.0) -> Scenario:
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=t_end))


@pytest.fixture(scope="module")
def base():
    return short(Scenario.paper("corrected"))


# --------------------------------------------------------------------------- Wilson
@pytest.mark.parametrize("k, n, lo, hi", [
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (score, no continuity correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_interval_matches_published_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_interval_is_symmetric_and_contains_the_estimate():
    for k, n in ((0, 10), (3, 10), (10, 10), (500, 1000), (999, 1000)):
        lo, hi = wilson_interval(k, n)
        assert 0 <= lo <= k / n <= hi <= 1
        assert wilson_interval(n - k, n) == pytest.approx((1 - hi, 1 - lo), abs=1e-12)
    with pytest.raises(ValueError, match="0 <= k <= n"):
        wilson_interval(11, 10)


def test_summary_counts_and_percentiles():
    rows = ([{"outcome": "settled", "settle_time_s": float(t)} for t in range(1, 11)]
            + [{"outcome": "fell", "settle_time_s": None}] * 3
            + [{"outcome": "completed", "settle_time_s": None}] * 2)
    s = summarise(rows, 2.0, "local (1 process)")
    assert (s["n"], s["n_settled"], s["n_fell"], s["n_diverged"], s["n_completed"]) == (15, 10, 3, 0, 2)
    assert s["success_rate"] == pytest.approx(10 / 15)
    assert s["success_ci95"] == pytest.approx(list(wilson_interval(10, 15)))
    assert s["settle_time_s"] == {"p50": 5.5, "p90": pytest.approx(9.1), "max": 10.0}
    assert s["runs_per_s"] == 7.5 and s["backend"] == "local (1 process)"


# --------------------------------------------------------------------------- sampling
def test_run_values_are_a_pure_function_of_seed_and_index(base):
    spec = MonteCarloSpec(n=50, seed=7, vary=VARY, initial=(("theta", (-0.3, 0.3)),))
    small = dataclasses.replace(spec, n=10)
    assert sample_points(small, base) == sample_points(spec, base)[:10]
    # any index alone, in any order, gives the same point
    assert [sample_point(spec, base, i) for i in (42, 3, 17)] == \
           [sample_points(spec, base)[i] for i in (42, 3, 17)]
    other = sample_points(dataclasses.replace(spec, seed=8), base)
    assert all(a.values != b.values for a, b in zip(sample_points(spec, base), other))
    pts = sample_points(spec, base)
    assert len({p.values for p in pts}) == 50 and len({p.noise_seed for p in pts}) == 50


def test_draw_order_and_names(base):
    spec = MonteCarloSpec(n=3, vary=(("J_c", 0.1), ("m_p", 0.2)), initial=(("theta_dot", (0, 1)), ("theta", (0, .1))))
    assert spec.names == ("m_p", "J_c", "theta", "theta_dot")      # PARAM_NAMES, then Initial order
    assert [k for k, _ in sample_point(spec, base, 0).values] == list(spec.names)


@pytest.mark.parametrize("dist, sd_over_half", [("uniform", 1 / math.sqrt(3)),
                                                 ("normal", 0.5 * 0.8796)])
def test_distributions_stay_in_the_interval_with_the_stated_spread(base, dist, sd_over_half):
    # normal: sigma = w/2, truncated at 2 sigma; the sd of N(0,1) truncated at +-2 is 0.8796
    spec = MonteCarloSpec(n=4000, seed=3, distribution=dist, vary=(("m_p", 0.2),))
    x = np.array([p.as_dict()["m_p"] for p in sample_points(spec, base)])
    lo, hi = intervals(spec, base)["m_p"]
    assert (lo, hi) == pytest.approx((3.0 * 0.8, 3.0 * 1.2))
    assert x.min() >= lo and x.max() <= hi
    half = 0.5 * (hi - lo)
    assert abs(x.mean() - 3.0) < 4 * half * sd_over_half / math.sqrt(x.size)
    assert x.std() / half == pytest.approx(sd_over_half, rel=0.05)


def test_apply_point_varies_the_true_vehicle_only(base):
    spec = MonteCarloSpec(n=2, vary=VARY, initial=(("theta", (-0.3, 0.3)),))
    p = sample_point(spec, base, 1)
    sc = apply_point(base, p)
    vals = p.as_dict()
    for k in ("m_p", "l", "J_c"):
        assert getattr(sc.vehicle, k) == vals[k] != getattr(base.vehicle, k)
    assert sc.vehicle.m_c == base.vehicle.m_c
    assert sc.controller.nominal == base.controller.nominal      # the controller keeps its nominal
    assert sc.initial.theta == vals["theta"] and sc.initial.x_e == base.initial.x_e


# --------------------------------------------------------------------------- spec
@pytest.mark.parametrize("kw, match", [
    ({"n": 0}, "montecarlo.n = 0"),
    ({"seed": -1}, "montecarlo.seed = -1"),
    ({"distribution": "cauchy"}, r"montecarlo.distribution = 'cauchy': must be one of \['uniform', 'normal'\]"),
    ({"vary": (("mass", 0.1),)}, "montecarlo.vary.mass: unknown parameter"),
    ({"vary": (("m_p", 1.0),)}, "montecarlo.vary.m_p = 1.0: must be a relative half-width"),
    ({"vary": (("m_p", True),)}, "montecarlo.vary.m_p = True"),
    ({"initial": (("theta", (0.3, -0.3)),)}, "lo <= hi"),
    ({"initial": (("theta", (-2.0, 0.3)),)}, r"within \(-pi/2, pi/2\)"),
    ({"initial": (("tilt", (0, 1)),)}, "montecarlo.initial.tilt: unknown"),
    ({"torque_limit": -1.0}, "montecarlo.torque_limit = -1.0"),
])
def test_spec_rejects_bad_values(kw, match):
    with pytest.raises(ValueError, match=match):
        MonteCarloSpec(**kw)


def test_command_line_overrides(base):
    spec = study_spec(base, n=5, seed=9)
    assert (spec.n, spec.seed, spec.distribution) == (5, 9, Distribution.UNIFORM)
    with pytest.raises(ValueError, match="--n = 0"):
        study_spec(base, n=0)
    with pytest.raises(ValueError, match="--seed = -3"):
        study_spec(base, seed=-3)


# --------------------------------------------------------------------------- batch
def test_chunks_shrink_towards_the_end_and_cover_every_item():
    for n, w in ((999, 2), (1000, 1), (5, 4), (4000, 8), (17, 2)):
        items = list(range(n))
        parts = chunks(items, w)
        assert [x for c in parts for x in c] == items            # consecutive, each once
        sizes = [len(c) for c in parts]
        assert sizes == sorted(sizes, reverse=True) and max(sizes) <= 200
        assert all(s >= 16 for s in sizes[:-1])
    # 999 runs on 2 workers: halves of what is left, two chunks a round, 16 at the end
    assert [len(c) for c in chunks(list(range(999)), 2)] == [200, 200, 150, 150, 75, 75, 38, 38,
                                                          19, 19, 16, 16, 3]
    assert chunks([], 2) == []


def test_chunking_changes_no_row(base):
    spec = MonteCarloSpec(n=6, seed=11, vary=VARY, initial=(("theta", (-0.3, 0.3)),))
    batch, points = plan(base, spec)
    whole = run_chunk(batch, points)
    parts = [r for part in chunks(points, 3, min_size=1) for r in run_chunk(batch, part)]
    assert [len(c) for c in chunks(points, 3, min_size=1)] == [1, 1, 1, 1, 1, 1]
    backwards = [r for part in reversed([points[i:i + 1] for i in range(6)])
                 for r in run_chunk(batch, part)][::-1]
    assert whole == parts == backwards
    assert [r["run"] for r in whole] == list(range(6))
    assert len({r["max_abs_theta"] for r in whole}) == 6    # the runs really differ


def test_local_processes_equal_one_process(base):
    spec = MonteCarloSpec(n=4, seed=2, vary=VARY)
    batch, points = plan(base, spec)
    assert run_points(batch, points, LocalBackend(2)) == run_points(batch, points, LocalBackend(1))


def test_rows_carry_the_run_and_its_results(base):
    spec = MonteCarloSpec(n=2, seed=0, vary=VARY)
    batch, points = plan(base, spec)
    r = run_chunk(batch, points[1:])[0]
    assert list(r) == ["run", "m_p", "J_c", "l", "outcome", "settle_time_s", "t_fall_s",
                       "max_abs_theta", "peak_torque", "final_position_error", "peak_current_A",
                       "max_abs_err_theta", "n_saturated", "n_status"]
    assert r["peak_current_A"] is None and r["max_abs_err_theta"] is None   # no [motors]/[sensors]
    assert r["run"] == 1 and r["outcome"] in ("settled", "completed")
    assert r["max_abs_theta"] >= abs(base.initial.theta) and r["peak_torque"] > 0


def test_export_scenario_is_the_run(base):
    spec = MonteCarloSpec(n=5, seed=4, vary=VARY, initial=(("theta", (-0.2, 0.2)),))
    sc = export_scenario(base, spec, 3)
    vals = sample_point(spec, base, 3).as_dict()
    assert sc.vehicle.l == vals["l"] and sc.initial.theta == vals["theta"]
    assert sc.sim == base.sim
    with pytest.raises(ValueError, match="--export-run = 5: must be a run index with 0 <= K < n = 5"):
        export_scenario(base, spec, 5)


def test_batch_is_picklable(base):
    import pickle
    batch = Batch(base)
    assert pickle.loads(pickle.dumps(batch)) == batch


def test_montecarlo_section_round_trips_through_toml(tmp_path):
    from pathlib import Path

    from wipcas.io.config import load_scenario, scenario_to_toml
    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "robust.toml")
    spec = sc.montecarlo
    assert spec.vary == (("m_p", 0.2), ("J_c", 0.2), ("l", 0.2)) and spec.torque_limit == 30.0
    assert (spec.sensor_noise.theta, spec.sensor_noise.theta_dot) == (0.002, 0.01)
    p = tmp_path / "rt.toml"
    p.write_text(scenario_to_toml(dataclasses.replace(
        sc, montecarlo=dataclasses.replace(spec, initial=(("theta", (-0.3, 0.3)),), distribution="normal"))))
    back = load_scenario(p).montecarlo
    assert back.initial == (("theta", (-0.3, 0.3)),) and back.distribution is Distribution.NORMAL
    assert dataclasses.replace(back, initial=(), distribution="uniform") == spec


def test_study_noise_and_torque_limit_reach_every_run(base):
    from wipcas.sim.scenario import Noise
    spec = MonteCarloSpec(n=3, seed=1, vary=VARY, torque_limit=25.0,
                          sensor_noise=Noise(theta=0.002, theta_dot=0.01))
    batch, points = plan(base, spec)
    scs = [batch.scenario(p) for p in points]
    assert all(s.controller.torque_limit == 25.0 and s.noise.theta == 0.002 for s in scs)
    assert len({s.noise.seed for s in scs}) == 3          # a noise stream of its own per run
    assert [s.noise.seed for s in scs] == [p.noise_seed for p in points]
    quiet = plan(base, dataclasses.replace(spec, sensor_noise=None))[0].scenario(points[0])
    assert not quiet.noise.active and quiet.noise == base.noise   # no noise: nothing to seed
    rows, rows_quiet = run_chunk(batch, points[:1]), run_chunk(
        plan(base, dataclasses.replace(spec, sensor_noise=None))[0], points[:1])
    assert rows[0]["final_position_error"] != rows_quiet[0]["final_position_error"]   # noise acts
