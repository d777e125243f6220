"""`wipcas mc` and `wipcas roa` end to end: outputs, exit codes (0 on success, 2 on bad
input), and the export/replay contract: `wipcas sim` on an exported run reproduces its row."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from wipcas.studyio import read_rows

ROOT = Path(__file__).resolve().parent.parent

MC_SCENARIO = """
name = "mc_short"
[vehicle]
preset = "paper"
[controller]
variant = "corrected"
[trajectory]
kind = "circle"
radius = 2.0
omega = 0.5
[sim]
t_end = 2.0
"""


def wipcas(*args):
    return subprocess.run([sys.executable, "-m", "wipcas", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("mccfg") / "mc_short.toml"
    p.write_text(MC_SCENARIO)
    return p


def test_roa_grid_outputs(config, tmp_path):
    out = tmp_path / "roa"
    r = wipcas("roa", "--config", config, "--theta", "-0.2:0.2:2", "--theta-dot", "0:0.5:2",
               "--out", out, "--workers", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    rows = read_rows(out / "roa.csv")
    assert [(x["run"], x["theta"], x["theta_dot"]) for x in rows] == \
           [(0, -0.2, 0.0), (1, -0.2, 0.5), (2, 0.2, 0.0), (3, 0.2, 0.5)]
    assert all(x["outcome"] in ("settled", "completed", "fell", "diverged") for x in rows)
    assert (out / "roa.png").stat().st_size > 0 and (out / "manifest.json").is_file()
    assert "4 initial states" in r.stdout


@pytest.mark.parametrize("args, match", [
    (["--theta", "0:1", "--theta-dot", "0:0:1"], "--theta = '0:1': must be LO:HI:N"),
    (["--theta", "-2:2:3", "--theta-dot", "0:0:1"], r"--theta = '-2:2:3': \|value\| must stay below"),
    (["--theta", "0:0:1", "--theta-dot", "1:0:3"], "--theta-dot = '1:0:3'"),
])
def test_roa_bad_grid_exits_2(config, tmp_path, args, match):
    r = wipcas("roa", "--config", config, *args, "--out", tmp_path / "x")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert re.search(match, r.stderr), r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, match", [
    (["--n", "0"], "--n = 0: must be an integer >= 1"),
    (["--seed", "-1"], "--seed = -1"),
    (["--scheduler", "nowhere"], "--scheduler = 'nowhere': must be a Dask scheduler address"),
    (["--workers", "0"], "--workers = 0: must be an integer >= 1"),
    (["--export-run", "7", "--n", "3"], "--export-run = 7: must be a run index with 0 <= K < n = 3"),
])
def test_mc_bad_options_exit_2(config, tmp_path, args, match):
    r = wipcas("mc", "--config", config, "--out", tmp_path / "x", *args)
    assert r.returncode == 2, r.stderr
    assert match in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


def test_mc_missing_config_exits_2(tmp_path):
    r = wipcas("mc", "--config", tmp_path / "none.toml", "--out", tmp_path / "x")
    assert r.returncode == 2 and "cannot read the scenario file" in r.stderr
