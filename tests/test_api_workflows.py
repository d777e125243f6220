"""Issue 20, B9: tuning, Monte Carlo and comparison reachable from the top package by use, and
SimResult.to_pandas() with units."""
import dataclasses
import importlib
import subprocess
import sys

import numpy as np
import pytest

import wipcas


def test_the_api_modules_are_attributes_and_importable_as_before():
    import wipcas.tune as t1
    import wipcas.design.tune as t2
    assert wipcas.tune is t1 is t2
    assert wipcas.montecarlo is importlib.import_module("wipcas.studies.montecarlo")
    assert wipcas.compare is importlib.import_module("wipcas.analysis.compare")
    for f in (wipcas.tune.tune, wipcas.montecarlo.study, wipcas.compare.compare,
              wipcas.SimResult.to_pandas):
        assert f.__doc__ and len(f.__doc__) > 80
    assert {"tune", "montecarlo", "compare"} <= set(wipcas.__all__)


def test_tune_from_python_designs_the_files_gains():
    sc = wipcas.load_scenario("vehicles/desktop", require_gains=False)
    tuned = wipcas.tune.tune(sc)
    from wipcas.design.tune import design_for
    assert tuned.controller.gains == design_for(sc).gains
    assert tuned.controller.actuation is sc.actuation


def test_montecarlo_study_object_has_runs_and_summary():
    sc = wipcas.Scenario.paper()
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=1.0))
    st = wipcas.montecarlo.study(sc, n=3, seed=5)
    assert len(st.runs) == 3 and st.summary["n"] == 3
    assert set(st.columns) >= {"outcome", "settle_time_s"}
    again = wipcas.montecarlo.study(sc, n=3, seed=5)
    assert again.runs == st.runs                                   # seeded
    df = st.to_pandas()
    assert len(df) == 3 and df.attrs["summary"]["n"] == 3


def test_compare_from_python():
    sc = wipcas.Scenario.paper()
    rows = wipcas.compare.compare(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.5)))
    assert set(rows) >= {"corrected", "lqr"}
    assert all("effort_N2m2s" in r for r in rows.values())


def test_to_pandas_has_the_columns_and_their_units():
    sc = wipcas.Scenario.paper()
    res = wipcas.simulate(dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.3)))
    df = res.to_pandas()
    assert list(df.columns) == list(res.columns)
    np.testing.assert_array_equal(df["theta"].to_numpy(), res.columns["theta"])
    u = df.attrs["units"]
    assert u["t"] == "s" and u["theta"] == "rad" and u["tau_l"] == "N m" and u["v"] == "m/s"
    assert all(u[k] is not None for k in res.columns), [k for k in res.columns if u[k] is None]
    assert df.attrs["metrics"]["outcome"] == res.metrics["outcome"]


def test_to_pandas_without_pandas_says_how_to_install_it():
    code = ("import sys; sys.modules['pandas'] = None\n"
            "import dataclasses, wipcas\n"
            "sc = wipcas.Scenario.paper(); sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=0.05))\n"
            "r = wipcas.simulate(sc)\n"
            "try:\n    r.to_pandas()\nexcept ImportError as e:\n    print('IE', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "IE SimResult.to_pandas() needs pandas" in out.stdout and "wipcas[pandas]" in out.stdout, out.stderr
