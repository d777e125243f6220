"""make validate's identification part (wipcas.io.idvalidate, issue 19): MuJoCo logs of two
rigid vehicles of different size are written in the log format and identified from the files
within 3 % of the truth and inside the 95 % intervals; the check catches a miss; a foreign
output directory is refused before anything runs."""
from __future__ import annotations

import os

import pytest

pytest.importorskip("mujoco")

from wipcas.analysis import validate as va  # noqa: E402
from wipcas.cli.app import main as wipcas_main  # noqa: E402
from wipcas.io import idvalidate  # noqa: E402
from wipcas.io.logs import read_log  # noqa: E402


@pytest.fixture(autouse=True)
def _cache(monkeypatch, tmp_path_factory):
    if "WIPCAS_CACHE_DIR" not in os.environ:
        monkeypatch.setenv("WIPCAS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_the_two_cases_are_vehicles_of_different_size():
    a, b = (c.truth() for c in va.ID_CASES)
    assert a.r / b.r >= 4 and a.l / b.l >= 4
    assert (a.m_p + a.m_c + 2 * a.m_w) / (b.m_p + b.m_c + 2 * b.m_w) >= 5


def _row(**kw):
    base = {"case": "c", "name": "l", "truth": 1.0, "value": 1.01, "lo": 0.99, "hi": 1.03,
            "error": 0.01, "inside": True, "reported": True, "ok": True}
    return {**base, **kw}


def test_check_catches_an_error_above_3_percent_and_a_truth_outside_the_interval():
    assert va.id_check([_row()]) == []
    far = va.id_check([_row(value=1.04, error=0.04, lo=1.0, hi=1.08)])
    assert len(far) == 1 and "4.00 %" in far[0]
    out = va.id_check([_row(value=1.02, error=0.02, lo=1.01, hi=1.03, inside=False)])
    assert len(out) == 1 and "outside the 95 % interval" in out[0]
    assert "not identifiable" in va.id_check([_row(reported=False)])[0]


def test_rows_compare_the_table_with_the_rigid_vehicles_truth():
    case = va.ID_CASES[1]
    l_true = case.truth().l
    rows = va.id_rows(case, [{"name": "l", "value": l_true * 1.05, "lo": l_true * 0.9,
                              "hi": l_true * 1.1, "reported": True}])
    assert rows[0]["truth"] == l_true and rows[0]["inside"]
    assert rows[0]["error"] == pytest.approx(0.05) and not rows[0]["ok"]


def test_foreign_output_directory_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "val"
    out.mkdir()
    (out / "mine.txt").write_text("not wipcas's")
    assert idvalidate.main(["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mine.txt" in err
    assert (out / "mine.txt").read_text() == "not wipcas's"
    assert idvalidate.main(["--out", str(tmp_path / "new"), "--duration", "nan"]) == 2


@pytest.mark.slow
def test_mujoco_logs_of_two_vehicles_are_identified_within_3_percent_and_their_intervals(
        tmp_path, capsys):
    out = tmp_path / "validate"
    rows = idvalidate.run(out, duration_s=8.0)
    assert {r["case"] for r in rows} == {c.name for c in va.ID_CASES}
    for case in va.ID_CASES:
        mine = [r for r in rows if r["case"] == case.name]
        assert sorted(r["name"] for r in mine) == sorted(case.free)
        for r in mine:
            assert r["reported"], r
            assert abs(r["value"] / r["truth"] - 1) < 0.03, r
            assert r["lo"] <= r["truth"] <= r["hi"], r
        # the written log: wipcas's header, the truth in comments, the documented format
        path = out / f"{case.name}.csv"
        lines = path.read_text().splitlines()
        assert lines[0].startswith("# written by wipcas validate")
        assert any(f"l = {case.truth().l!r}" in ln for ln in lines if ln.startswith("#"))
        lg = read_log(path)
        assert lg.columns == ("theta", "v", "omega", "theta_dot") and lg.t.size == 801
    assert va.id_check(rows) == []
    assert "| rigid_small | J_c |" in (out / "identification.md").read_text()
    # the written scenario repeats the fit through the command line
    small = va.ID_CASES[1]
    assert wipcas_main(["identify", "--config", str(out / f"{small.name}.toml"), "--log",
                        str(out / f"{small.name}.csv"), "--out", str(tmp_path / "id.toml")]) == 0
    assert f"l = {next(r['value'] for r in rows if r['case'] == small.name and r['name'] == 'l'):.6g}" \
        in capsys.readouterr().out
    # a second run replaces the directory wipcas wrote
    assert idvalidate.run(out, duration_s=3.0, cases=(small,))
    assert not (out / f"{va.ID_CASES[0].name}.csv").exists()
