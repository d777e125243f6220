"""Issue 20, B6: another robot's run is not graded against the paper's claims, and its figures
are titled by content, not as the paper's Fig. 5-10."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

import wipcas
from wipcas.io.config import load_scenario, scenario_to_toml
from wipcas.io.rundir import write_run
from wipcas.sim.run import simulate

ROOT = Path(__file__).resolve().parent.parent


def _short(sc, t_end=0.3):
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, t_end=t_end))


def _titles(res):
    return [f._suptitle.get_text() for f in res.plot().values() if f._suptitle is not None]


@pytest.mark.slow
def test_another_robot_gets_no_claims_and_content_titles(tmp_path):
    sc = _short(load_scenario(ROOT / "scenarios" / "vehicles" / "heavy_short_tuned.toml"))
    res = simulate(sc)
    write_run(res, tmp_path / "run", formats=())
    assert not (tmp_path / "run" / "claims.md").exists()
    assert (tmp_path / "run" / "metrics.json").is_file()
    titles = _titles(res)
    assert titles and not any(t.startswith("Fig.") for t in titles), titles
    assert any(t.startswith("posture tracking errors") for t in titles)


def test_the_paper_vehicle_keeps_claims_and_figure_numbers(tmp_path):
    sc = _short(load_scenario(ROOT / "scenarios" / "line_rk.toml"))
    assert sc.vehicle == wipcas.Params.paper()
    res = simulate(sc)
    write_run(res, tmp_path / "run", formats=())
    assert (tmp_path / "run" / "claims.md").is_file()
    titles = _titles(res)
    assert any(t.startswith("Fig. 6: posture tracking errors") for t in titles), titles
