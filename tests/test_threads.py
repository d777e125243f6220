"""Issue 14, sections 5 and 8: cvodes on several threads gives the sequential numbers bit for
bit, and ``[sim] max_wall_s`` covers the integration only (a cold and a warm compile cache
give the same outcome).  The threaded runs happen in a child process (on a broken build they
segfault), every subprocess under a hard timeout."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from wipcas.sim import compiler

ROOT = Path(__file__).resolve().parent.parent


def _env(cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WIPCAS_")}
    env["WIPCAS_CACHE_DIR"] = str(cache)
    return env


_THREADS = textwrap.dedent("""
    import dataclasses, hashlib, json
    from concurrent.futures import ThreadPoolExecutor
    import numpy as np
    from wipcas import load_scenario
    from wipcas.sim.run import simulate_batch
    from wipcas.sim.scenario import Noise, Push, SimOptions

    # the LQR loop: small, so its cvodes library compiles in seconds
    base = dataclasses.replace(load_scenario("scenarios/paper_lqr.toml"),
                               sim=SimOptions(t_end=1.5, integrator="cvodes"))
    scs = [dataclasses.replace(base, noise=Noise(theta=0.002, theta_dot=0.01, seed=i),
                               vehicle=base.vehicle.replace(m_p=2.6 + 0.1 * i),
                               push=Push(t=0.7, theta_dot=0.2 * (i % 3)) if i % 2 else None)
           for i in range(8)]

    def digest(r):
        h = hashlib.sha256(r.message.encode())
        for k in sorted(r.columns):
            h.update(k.encode()); h.update(np.ascontiguousarray(r.columns[k]).tobytes())
        return h.hexdigest()

    sequential = [digest(r) for r in simulate_batch(scs)]
    chunks = [scs[i:i + 2] for i in range(0, len(scs), 2)]       # a batch, 4 chunks
    with ThreadPoolExecutor(max_workers=4) as pool:
        threaded = [digest(r) for rs in pool.map(simulate_batch, chunks * 2) for r in rs]
    print(json.dumps({"sequential": sequential, "threaded": threaded,
                      "messages": [r.message for r in simulate_batch(scs[:2])]}))
""")


@pytest.mark.slow
def test_a_cvodes_batch_on_4_threads_with_noise_equals_the_sequential_runs(tmp_path):
    """Issue 14 section 5: on 4+ threads cvodes runs flipped to 'diverged' (shared integrator
    memory and statistics), with noise they segfaulted."""
    import json
    r = subprocess.run([sys.executable, "-c", _THREADS], cwd=ROOT, env=_env(tmp_path / "cache"),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["messages"] == ["completed", "completed"]
    assert got["threaded"] == got["sequential"] * 2          # bit for bit, every repetition
    assert len(set(got["sequential"])) == len(got["sequential"])   # the runs really differ


# --------------------------------------------------------------------------- budget
@pytest.mark.slow
@pytest.mark.skipif(compiler.compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("integrator", ["rk", "cvodes", "dopri5"])
def test_max_wall_s_gives_the_same_outcome_on_a_cold_and_a_warm_cache(tmp_path, integrator):
    """Issue 14 section 8: max_wall_s counted the compilation, so a small budget made a
    cold cache exit 4 and a warm one exit 0.  (The cvodes case uses the LQR loop, whose
    library compiles faster; every compilation takes longer than the budget.)"""
    import re
    src = "paper_lqr.toml" if integrator == "cvodes" else "paper.toml"
    text = (ROOT / "scenarios" / src).read_text()
    text = re.sub(r'^integrator = ', "# integrator = ", text, count=1, flags=re.M)  # the file's own
    text = text.replace("t_end = 20.0", f'max_wall_s = 1.0\nintegrator = "{integrator}"\nt_end = 1.0', 1)
    cfg = tmp_path / "small_budget.toml"
    cfg.write_text(text)
    cache = tmp_path / "cache"

    def sim(out):
        return subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg), "--out",
                               str(tmp_path / out), "--format", "none"], cwd=ROOT, env=_env(cache),
                              capture_output=True, text=True, timeout=300)
    cold = sim("cold")
    libs = [p.name for p in cache.glob("*.so")]
    assert libs and all(("_cv_" in n) == (integrator == "cvodes") for n in libs), cold.stderr
    warm = sim("warm")
    assert "Traceback" not in cold.stderr + warm.stderr
    assert (cold.returncode, warm.returncode) == (0, 0), (cold.stdout, warm.stdout)
    assert (tmp_path / "cold" / "trajectory.csv").read_bytes() == \
        (tmp_path / "warm" / "trajectory.csv").read_bytes()
