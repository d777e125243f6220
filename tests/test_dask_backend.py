"""The Dask backend gives the same rows as the local one, for the same seed, on a
``distributed.LocalCluster`` with 2 worker processes (each builds its closed loop itself)."""
from __future__ import annotations

import dataclasses

import distributed
import pytest

pytestmark = pytest.mark.slow          # whole CLI studies in subprocesses (docs/dev/testing.md)

from wipcas.studies.backends import BackendError, DaskBackend, LocalBackend, make_backend
from wipcas.studies.spec import MonteCarloSpec
from wipcas.studies.montecarlo import plan, run_points
from wipcas.sim.scenario import Scenario




@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as c:
        yield c


def test_dask_rows_equal_local_rows(cluster):
    base = Scenario.paper("corrected")
    base = dataclasses.replace(base, sim=dataclasses.replace(base.sim, t_end=1.5))
    spec = MonteCarloSpec(n=12, seed=5, vary=(("m_p", 0.2), ("l", 0.2), ("J_c", 0.2)),
                          initial=(("theta", (-0.3, 0.3)),))
    batch, points = plan(base, spec)
    local = run_points(batch, points, LocalBackend(1))
    dask = DaskBackend(cluster.scheduler_address)
    try:
        assert dask.n_workers == 2 and "dask tcp://127.0.0.1" in dask.name
        seen, meanwhile = [], []
        dask.meanwhile(lambda: meanwhile.append(len(seen)))
        remote = run_points(batch, points, dask, progress=seen.append)
        assert meanwhile == [0]                  # once, before the first chunk came back
        pids = dask.client.run(lambda: __import__("os").getpid())
    finally:
        dask.close()
    assert dask.name == "dask " + cluster.scheduler_address + " (2 worker threads)"  # after close
    assert remote == local                       # exactly, value for value
    assert sum(seen) == spec.n and len(seen) > 1   # chunked, progress per chunk
    assert len(set(pids.values())) == 2


def test_unreachable_scheduler_is_a_clean_error():
    with pytest.raises(BackendError, match=r"--scheduler = tcp://127.0.0.1:9: cannot connect"):
        DaskBackend("tcp://127.0.0.1:9", timeout_s=1.0)
    with pytest.raises(BackendError, match="--scheduler = 'localhost:8786': must be a Dask scheduler address"):
        make_backend(scheduler="localhost:8786")
    with pytest.raises(BackendError, match="--workers and --scheduler exclude each other"):
        make_backend(workers=2, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(BackendError, match="--workers = 0"):
        make_backend(workers=0)


def test_wipcas_mc_on_the_cluster_writes_the_local_runs(cluster, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from wipcas.io.tables import read_rows
    cfg = tmp_path / "study.toml"
    cfg.write_text(Path(__file__).resolve().parent.parent.joinpath("scenarios", "robust.toml")
                   .read_text().replace("t_end = 20.0", "t_end = 2.0"))
    outs = {}
    for label, flags in (("dask", ["--scheduler", cluster.scheduler_address]), ("local", ["--workers", "1"])):
        outs[label] = tmp_path / label
        r = subprocess.run([sys.executable, "-m", "wipcas", "mc", "--config", cfg, "--n", "16",
                            "--out", outs[label], "--quiet", *flags], capture_output=True, text=True,
                           timeout=300, cwd=Path(__file__).resolve().parent.parent)
        assert r.returncode == 0, r.stderr
    assert read_rows(outs["dask"] / "runs.csv") == read_rows(outs["local"] / "runs.csv")
    import json
    assert json.loads((outs["dask"] / "summary.json").read_text())["backend"].startswith("dask tcp://")
