"""A generated corpus of bad and extreme inputs through the CLI, in process (issue 10).

Every numeric key of every section x {nan, +inf, -inf, 1e308, a 400-digit integer, 0,
negative, string, bool, array, table}, plus structural, encoding, grid and output-path
cases.  For each: no exception escapes ``wipcas.cli.app.main`` (no traceback), the exit
code is 0, 2, 3 or 4; an exit 2 names the key (or the file / --out); a run writes a
complete run directory whose metrics.json is strict JSON (every number finite or null).
Runs are tiny (t_end = 0.05 s, max_wall_s = 20 s).  Most runs skip the figures
(``--format none``, figures cost seconds each); the 1e308 cases of FIGURE_KEYS write
them, so that non-finite values also go through the figures (test_rundir.py tests
the figures on NaN, inf and huge columns directly).
"""
from __future__ import annotations

import collections
import contextlib
import io
import json
import math
from dataclasses import fields
from pathlib import Path

import pytest

from wipcas.cli.app import main
from wipcas.io.config import GAIN_NAMES, INITIAL_NAMES
from wipcas.model.params import PARAM_NAMES
from wipcas.sim.scenario import Noise, SimOptions

ROOT = Path(__file__).resolve().parent.parent

SECTIONS = {
    "vehicle": 'preset = "paper"',
    "controller": 'variant = "corrected"\ngains = "defaults"',
    "trajectory": 'kind = "circle"\nradius = 2.0\nomega = 0.5',
    "sim": "t_end = 0.05\ndt_out = 0.01\nmax_wall_s = 20.0",
}
BAD_VALUES = {
    "nan": "nan", "inf": "inf", "-inf": "-inf", "1e308": "1e308", "int400": "9" * 400,
    "zero": "0", "negative": "-1.5", "string": '"abc"', "bool": "true", "array": "[1.0, 2.0]",
    "table": "{ a = 1 }",
}
#: 1e308 in these keys goes through the figures too (NaN torques; NaN reference and axes)
FIGURE_KEYS = ("m_p", "radius")
_SIM_NUMERIC = tuple(f.name for f in fields(SimOptions) if f.type in ("float", "int"))
_NOISE_NUMERIC = tuple(f.name for f in fields(Noise))


def numeric_keys() -> list[tuple[str, str]]:
    """(section, key) for every numeric key a scenario file has (read from the code, so a
    new key is covered automatically)."""
    keys = [("vehicle", k) for k in PARAM_NAMES]
    keys += [("controller", k) for k in GAIN_NAMES + ("torque_limit",)]
    keys += [("controller.nominal", k) for k in PARAM_NAMES]
    keys += [("trajectory", "radius"), ("trajectory", "omega")]
    keys += [("initial", k) for k in INITIAL_NAMES]
    keys += [("sim", k) for k in _SIM_NUMERIC]
    keys += [("noise", k) for k in _NOISE_NUMERIC]
    keys += [("push", "t"), ("push", "theta_dot")]
    return keys


def scenario_text(section: str | None = None, key: str | None = None, value: str | None = None,
                  name: str = "corpus") -> str:
    """The base scenario with ``[section] key = value`` set (added or replaced)."""
    parts = dict(SECTIONS)
    extra = {"controller.nominal": "", "initial": "", "noise": "", "push": "t = 0.02\ntheta_dot = 0.1"}
    if section is not None:
        body = {**parts, **extra}.get(section, "")
        lines = [ln for ln in body.splitlines() if not ln.startswith(f"{key} ")]
        if section == "vehicle" and key != "actuation":
            # a changed vehicle is not the paper's: it must state its actuation (issue 20, B2),
            # so that the case still exercises the key it is about
            lines.append('actuation = "wheel"')
        body = "\n".join(lines + [f"{key} = {value}"])
        if section in parts:
            parts[section] = body
        else:
            extra = {section: body}
    else:
        extra = {}
    text = f'name = "{name}"\n'
    for sec, body in {**parts, **extra}.items():
        text += f"\n[{sec}]\n{body}\n"
    return text


def _cases() -> list[tuple[str, dict]]:
    cases = []
    for section, key in numeric_keys():
        for vname, v in BAD_VALUES.items():
            cases.append((f"{section}.{key}={vname}",
                          dict(text=scenario_text(section, key, v), names=(key, section.split(".")[-1]),
                               figures=vname == "1e308" and key in FIGURE_KEYS)))
    base = scenario_text()
    structural = {
        "empty_file": "",
        "only_comments": "# nothing\n",
        "no_vehicle": base.replace('[vehicle]\npreset = "paper"\n', ""),
        "no_trajectory": base.replace('[trajectory]\nkind = "circle"\nradius = 2.0\nomega = 0.5\n', ""),
        "no_kind": base.replace('kind = "circle"\n', ""),
        "unknown_kind": base.replace('kind = "circle"', 'kind = "spiral"'),
        "kind_number": base.replace('kind = "circle"', "kind = 3"),
        "line_with_circle_keys": base.replace('kind = "circle"', 'kind = "line"'),
        "unknown_top_key": "colour = 1\n" + base,
        "unknown_section": base + "\n[extras]\na = 1\n",
        "unknown_vehicle_key": base.replace('preset = "paper"', 'preset = "paper"\nmass = 3.0'),
        "vehicle_not_table": base.replace('[vehicle]\npreset = "paper"\n', "") .replace(
            'name = "corpus"', 'name = "corpus"\nvehicle = 3'),
        "vehicle_array_of_tables": base.replace("[vehicle]", "[[vehicle]]"),
        "nominal_not_table": base.replace('variant = "corrected"', 'variant = "corrected"\nnominal = 5'),
        "duplicate_key": base.replace('preset = "paper"', 'preset = "paper"\npreset = "paper"'),
        "duplicate_section": base + '\n[vehicle]\npreset = "paper"\n',
        "variant_number": base.replace('variant = "corrected"', "variant = 5"),
        "variant_case": base.replace('variant = "corrected"', 'variant = "CORRECTED"'),
        "model_unknown": base.replace('preset = "paper"', 'preset = "paper"\nmodel = "magic"'),
        "actuation_unknown": base.replace('preset = "paper"', 'preset = "paper"\nactuation = "hover"'),
        "preset_unknown": base.replace('preset = "paper"', 'preset = "moon"'),
        "no_preset_no_params": base.replace('preset = "paper"', ""),
        "integrator_unknown": base.replace("t_end = 0.05", 't_end = 0.05\nintegrator = "euler"'),
        "method_number": base.replace("t_end = 0.05", "t_end = 0.05\nmethod = 3"),
        "gains_unknown": base.replace('gains = "defaults"', 'gains = "mine"'),
        "name_empty": base.replace('name = "corpus"', 'name = ""'),
        "name_number": base.replace('name = "corpus"', "name = 5"),
        "name_newline": base.replace('name = "corpus"', 'name = "a\\nb"'),
        "name_tab": base.replace('name = "corpus"', 'name = "a\\tb"'),
        "name_huge": base.replace('name = "corpus"', f'name = "{"n" * 10000}"'),
        "name_unicode": base.replace('name = "corpus"', 'name = "Rad ẞ ✓"'),
        "unterminated_string": base.replace('name = "corpus"', 'name = "corpus'),
        "deep_inline_table": base + "\n[noise]\ntheta = " + "{ a = " * 50 + "1" + " }" * 50 + "\n",
        # issue 14 §9: refused before parsing (Python's TOML parser recurses per level); a
        # 100,000-part dotted key is in test_config_hostile.py (in a memory-limited process)
        "deep_array_100k": base + "\n[noise]\ntheta = " + "[" * 100_000 + "]" * 100_000 + "\n",
        "deep_inline_table_50k": base + "\n[noise]\ntheta = " + "{ a = " * 50_000 + "1" + " }" * 50_000 + "\n",
        "huge_array": base.replace("radius = 2.0", "radius = [" + ", ".join(["1.0"] * 10000) + "]"),
        "crlf_line_endings": base.replace("\n", "\r\n"),
        "grid_not_multiple": base.replace("t_end = 0.05", "t_end = 0.015"),
        "dt_out_above_t_end": base.replace("dt_out = 0.01", "dt_out = 0.1"),
        "dt_out_tiny": base.replace("dt_out = 0.01", "dt_out = 1e-9"),
        "t_end_huge_wall_small": base.replace("t_end = 0.05", "t_end = 1e6").replace(
            "max_wall_s = 20.0", "max_wall_s = 10.0"),
        "t_end_1e308": base.replace("t_end = 0.05", "t_end = 1e308"),
        "rtol_huge": base.replace("t_end = 0.05", "t_end = 0.05\nrtol = 1e308"),
        # 10^9 RK steps: stopped by the wall-clock budget inside the integration (exit 4)
        "rk_step_tiny_budget": base.replace("t_end = 0.05", 't_end = 1.0\nintegrator = "rk"\n'
                                            "rk_step = 1e-9").replace("max_wall_s = 20.0",
                                                                     "max_wall_s = 1.0"),
        "rk_step_not_dividing": base.replace("t_end = 0.05", 't_end = 0.05\nintegrator = "rk"\nrk_step = 0.003'),
        "push_after_end": base + "\n[push]\nt = 1.0\ntheta_dot = 0.1\n",
        "push_off_grid": base + "\n[push]\nt = 0.015\ntheta_dot = 0.1\n",
        "push_missing_key": base + "\n[push]\nt = 0.02\n",
        "theta_upright_limit": base + "\n[initial]\ntheta = 1.5708\n",
        "int_beyond_digit_limit": base.replace("omega = 0.5", "omega = " + "9" * 5000),
    }
    for name, text in structural.items():
        cases.append((f"structure:{name}", dict(text=text, names=())))
    raw = scenario_text().encode()
    encoding = {
        "latin1": scenario_text(name="caf\xe9").encode("latin-1"),
        "binary": bytes(range(256)) * 4,
        "utf8_bom": b"\xef\xbb\xbf" + raw,
        "utf16": scenario_text().encode("utf-16"),
        "nul_bytes": raw.replace(b"[sim]", b"[sim]\x00"),
        "surrogate_bytes": raw.replace(b"corpus", b"corp\xed\xa0\x80us"),
        "too_big": raw + b"#" * 2_000_000,
    }
    for name, data in encoding.items():
        cases.append((f"encoding:{name}", dict(raw=data, names=())))
    for name, path in (("dev_zero", "/dev/zero"), ("dev_null", "/dev/null"), ("directory", "/tmp"),
                       ("missing", "/nonexistent/x.toml"), ("empty_path", "")):
        cases.append((f"path:{name}", dict(path=path, names=())))
    return cases


CASES = _cases()


def run_cli(argv) -> tuple[int, str, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)   # an exception here is a traceback for a user: the test fails
    return rc, out.getvalue(), err.getvalue()


def _strict_json(text: str):
    def no_constant(c):
        raise AssertionError(f"metrics.json holds {c}")
    return json.loads(text, parse_constant=no_constant)


def _finite_or_null(x, where="metrics"):
    if isinstance(x, dict):
        for k, v in x.items():
            _finite_or_null(v, f"{where}.{k}")
    elif isinstance(x, float):
        assert math.isfinite(x), where


def check_case(tmp: Path, name: str, case: dict) -> int:
    cfg = Path(case["path"]) if "path" in case else tmp / "case.toml"
    if "path" in case:
        pass
    elif "raw" in case:
        cfg.write_bytes(case["raw"])
    else:
        cfg.write_text(case["text"], encoding="utf-8")
    out = tmp / "run"
    fmt = "png" if case.get("figures") else "none"
    rc, stdout, stderr = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", fmt])
    assert "Traceback" not in stderr + stdout, name
    assert rc in (0, 2, 3, 4), (name, rc, stderr)
    if rc == 2:
        msg = stderr.strip()
        assert "\n" not in msg and msg.startswith("wipcas: error: "), (name, msg)
        assert str(cfg) in msg or (case.get("path") == "" and '--config = ""' in msg), (name, msg)
        for word in case["names"]:
            assert word in msg, (name, word, msg)
        assert not out.exists(), name
    else:
        assert (out / "manifest.json").is_file(), name
        m = _strict_json((out / "metrics.json").read_text())
        _finite_or_null(m)
        assert {"settled": 0, "completed": 0, "fell": 3, "diverged": 4}[m["outcome"]] == rc, name
        assert len(stdout.strip().splitlines()) == 1, (name, stdout)
        if m["outcome"] == "diverged":
            assert m["t_diverged"] is not None, name
        if fmt == "png":
            assert (out / "fig5_xy.png").is_file() and (out / "fig_torques.png").is_file(), name
    return rc


def test_corpus_size():
    numeric = [c for c, _ in CASES if not c.startswith(("structure:", "encoding:", "path:"))]
    assert len(numeric) == len(numeric_keys()) * len(BAD_VALUES) and len(CASES) >= 200


@pytest.mark.slow
def test_corpus(tmp_path, capsys):
    hist, failures = collections.Counter(), []
    for i, (name, case) in enumerate(CASES):
        d = tmp_path / f"c{i}"
        d.mkdir()
        try:
            hist[check_case(d, name, case)] += 1
        except AssertionError as err:
            failures.append(f"{name}: {err}")
    with capsys.disabled():
        print(f"\ncorpus: {len(CASES)} cases, exit codes {dict(sorted(hist.items()))}, "
              f"failures {len(failures)}")
    assert not failures, "\n".join(failures[:30])


@pytest.mark.parametrize("out_name", ["file", "file/sub", "/proc/x", "/dev/null", "", "nonrun_dir"])
def test_output_locations_checked_before_the_run(tmp_path, out_name, monkeypatch):
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text())
    (tmp_path / "file").write_text("keep me")
    (tmp_path / "nonrun_dir").mkdir()
    (tmp_path / "nonrun_dir" / "notes.txt").write_text("mine")
    out = out_name if out_name.startswith("/") or out_name == "" else str(tmp_path / out_name)
    import wipcas.sim.run as cl
    monkeypatch.setattr(cl, "simulate", lambda sc: pytest.fail("simulated before checking --out"))
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", out, "--format", "none"])
    assert rc == 2 and "--out" in err and "\n" not in err.strip(), err
    assert (tmp_path / "file").read_text() == "keep me"
    assert (tmp_path / "nonrun_dir" / "notes.txt").read_text() == "mine"


def test_read_only_location(tmp_path, monkeypatch):
    """A read-only mount (simulated: creating the staging directory fails with EROFS)."""
    import errno
    import tempfile
    cfg = tmp_path / "ok.toml"
    cfg.write_text(scenario_text())

    def erofs(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")
    monkeypatch.setattr(tempfile, "mkdtemp", erofs)
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(tmp_path / "ro" / "run")])
    assert rc == 2 and "Read-only file system" in err and "--out" in err
