"""compute_metrics's fast non-finite check gives the full scan's answer (identical metrics)."""
import dataclasses
import math

import numpy as np
import pytest

from wipcas.sim import metrics as M
from wipcas.sim.result import SimResult
from wipcas.sim.scenario import Scenario


def scan(t, columns):
    """The sample-by-sample scan (the definition)."""
    first = None
    for v in columns.values():
        v = np.asarray(v, dtype=float)
        if v.shape != t.shape:
            continue
        idx = np.flatnonzero(~np.isfinite(v))
        if idx.size and (first is None or idx[0] < first):
            first = int(idx[0])
    return None if first is None else float(t[first])


def result(columns, t, sc, **kw):
    base = dict(fell=False, t_fall=None, diverged=False, message="completed", wall_time_s=0.01)
    base.update(kw)
    return SimResult(t=t, columns=columns, scenario=sc, **base)


@pytest.mark.parametrize("case", ["clean", "nan_late", "inf_early", "neg_inf", "overflow_sum",
                                  "nan_and_inf", "bad_in_other_shape"])
def test_first_nonfinite_equals_scan(case):
    rng = np.random.default_rng(3)
    t = np.arange(501) * 0.01
    cols = {f"c{i}": rng.standard_normal(t.size) for i in range(6)}
    if case == "nan_late":
        cols["c3"][400] = np.nan
    elif case == "inf_early":
        cols["c5"][7] = np.inf
    elif case == "neg_inf":
        cols["c0"][100] = -np.inf
    elif case == "overflow_sum":        # finite values whose sum overflows: no bad sample
        cols["c1"][:] = 1e308
    elif case == "nan_and_inf":
        cols["c1"][50], cols["c2"][20] = np.inf, -np.inf
    elif case == "bad_in_other_shape":  # ignored by the scan: not on the grid
        cols["extra"] = np.array([np.nan, 1.0])
    assert M.first_nonfinite(t, cols) == scan(t, cols)


def _with_integrator(sc, name, **kw):
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, integrator=name, **kw))


@pytest.mark.parametrize("which", ["paper", "noise", "fall", "nan_injected"])
def test_metrics_identical_to_the_scan(which, monkeypatch):
    from wipcas.sim.run import simulate
    sc = Scenario.paper("corrected")
    sc = _with_integrator(sc, "dopri5", t_end=2.0)
    if which == "noise":
        from wipcas.io.config import load_scenario
        from pathlib import Path
        rob = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "robust.toml")
        sc = _with_integrator(rob, "dopri5", t_end=2.0)
    if which == "fall":
        # a torque limit far below what the controller asks for: the pendulum falls
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, torque_limit=0.05))
    r = simulate(sc)
    if which == "fall":
        assert r.fell, r.message
    if which == "nan_injected":
        cols = dict(r.columns)
        cols["tau_l"] = cols["tau_l"].copy()
        cols["tau_l"][150] = np.nan
        r = dataclasses.replace(r, columns=cols)
    fast = M.compute_metrics(r)
    monkeypatch.setattr(M, "first_nonfinite", scan)
    slow = M.compute_metrics(r)
    for k in ("wall_time_s",):
        fast.pop(k), slow.pop(k)
    assert fast == slow or all(
        (a == b) or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
        for a, b in zip(fast.values(), slow.values()))
    if which == "nan_injected":
        assert fast["outcome"] == "diverged"
