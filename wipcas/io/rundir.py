"""A run directory: trajectory.csv, metrics.json, scenario.toml, claims.md (runs of the paper's
vehicle only), figures, manifest.json.

    check_out_dir(out_dir)      -> Staging    (before a run: is the location writable?)
    write_run(result, out_dir)  -> metrics    (atomic: staged beside out_dir, renamed into place)
    read_run(run_dir)           -> (columns, metrics)   (refuses incomplete/inconsistent dirs)

Atomicity: everything is written into a temporary directory beside ``out_dir``;
``manifest.json`` (every file's size and SHA-256) is written last; then the
directory is swapped into place (:mod:`wipcas.io.outdir`: an earlier directory there
is replaced only if wipcas wrote it, and removed afterwards).  A failed or
interrupted run leaves an earlier result untouched; a reader checks the manifest.
"""
from __future__ import annotations

import csv
import json
import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from wipcas.base.errors import RunDirError
from wipcas.model.exported import STATE_NAMES
from wipcas.io.outdir import (FORMAT, MANIFEST, check_out_dir, check_out_file, export_path, recover,
                              sha256 as _sha256, staged_dir, write_manifest, write_text_atomic)
from wipcas.control.trajectory import REF_NAMES

_ORDER = (("t",) + STATE_NAMES + REF_NAMES
          + ("x_e", "y_e", "phi_e", "v_c", "omega_c", "v_c_dot", "omega_c_dot", "e_v", "e_omega", "s",
             "u_theta", "u_v", "tau_v", "tau_omega", "tau_l", "tau_r"))
#: metrics.json keys a reader relies on.
REQUIRED_METRICS = ("scenario", "variant", "outcome", "fell", "t_fall", "diverged", "message",
                    "settle_time_s", "max_abs_theta", "peak_torque", "wall_time_s")


# --------------------------------------------------------------------------- CSV
def csv_columns(columns: dict) -> list[str]:
    """Column order of trajectory.csv: t, states, references, errors, planner output,
    torques, estimates (fhat_*, ghat_*), true f_* and g_*, then anything else."""
    names = [n for n in _ORDER if n in columns]
    est = [n for n in columns if n.startswith(("fhat_", "ghat_"))]
    true = [n for n in columns if n.startswith(("f_", "g_"))]
    names += est + true
    return names + [n for n in columns if n not in names]


def write_csv(columns: dict, path: Path) -> None:
    """Write ``columns`` as CSV to ``path``: ``t``, the states, then the other columns in
    :func:`csv_columns` order, every float written exactly (``repr``)."""
    names = csv_columns(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with _naming(path), open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow([repr(float(x)) for x in row])


@contextmanager
def _naming(path):
    """An OSError of a write (which names no file) names ``path``."""
    try:
        yield
    except OSError as err:
        if err.filename is not None or err.errno is None:
            raise
        raise OSError(err.errno, err.strerror, str(path)) from None


def read_csv(path: Path) -> dict:
    """Columns of a trajectory.csv; RunDirError if it is empty, header-only, ragged or
    not numeric."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RunDirError(f"{path}: cannot read the trajectory: {err}") from None
    if not rows or not rows[0]:
        raise RunDirError(f"{path}: empty file (no header): the run directory is incomplete")
    names = rows[0]
    if len(rows) < 2:
        raise RunDirError(f"{path}: header only, no data rows: the run directory is incomplete")
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(names):
            raise RunDirError(f"{path}: line {i} has {len(row)} fields, the header {len(names)} "
                              "(file cut or damaged)")
    try:
        body = np.array(rows[1:], dtype=float)
    except ValueError as err:
        raise RunDirError(f"{path}: a value is not a number ({err})") from None
    if "t" not in names:
        raise RunDirError(f"{path}: no column 't'")
    return {n: body[:, i] for i, n in enumerate(names)}


# --------------------------------------------------------------------------- output location
# (the replace rule, staging, the swap and recovery: wipcas.io.outdir)


def _write_text(path: Path, text: str) -> None:
    with _naming(path), open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def _json_safe(x):
    """Non-finite floats become null (metrics.json is strict JSON)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def write_run(result, out_dir, formats=("png",), animation: str | None = None) -> dict:
    """Write every output of ``result`` into ``out_dir`` atomically; returns the metrics.
    An earlier run directory at ``out_dir`` is replaced only once everything is written.
    ``animation``: a file name (``.gif`` or ``.mp4``, see :mod:`wipcas.plots.animation`)
    to write the run's animation into the directory (listed in its manifest); None: none."""
    from wipcas.analysis import claims as claims_mod
    from wipcas.base.interrupt import deferred
    from wipcas.io.config import scenario_to_toml
    from wipcas.sim.metrics import compute_metrics
    with deferred():    # matplotlib's extension modules: a signal waits for their import's end
        from wipcas.plots.figures import write_figures

    metrics = compute_metrics(result)
    with staged_dir(out_dir) as staging:
        write_csv(result.columns, staging / "trajectory.csv")
        _write_text(staging / "metrics.json",
                    json.dumps(_json_safe(metrics), indent=2, allow_nan=False) + "\n")
        _write_text(staging / "scenario.toml", scenario_to_toml(result.scenario))
        # the paper's claims grade only the paper's vehicle; another robot gets no claims.md
        # and figures titled by content (issue 20, B6)
        paper = claims_mod.is_paper_scenario(result.scenario)
        family = result.scenario.controller.family
        if paper:
            verdicts = claims_mod.evaluate(result.columns, metrics, family.claims)
            info = {**metrics, "deviations": claims_mod.deviations(result.scenario)}
            _write_text(staging / "claims.md",
                        claims_mod.to_markdown([(metrics["scenario"], info, verdicts)]))
        if formats:                      # () = no figures (batch runs)
            write_figures(result.columns, {**metrics, "paper_vehicle": paper}, staging,
                          formats=formats, figures=family.figures)
        if animation is not None:
            from wipcas.plots.animation import write_animation
            veh = result.scenario.vehicle
            with _naming(staging / animation):
                write_animation(result.columns, {"r": veh.r, "l": veh.l, "d": veh.d},
                                metrics, staging / animation)
    return metrics


# --------------------------------------------------------------------------- reading
def verify_run_dir(run_dir) -> dict:
    """The manifest of a complete, consistent run directory; RunDirError otherwise.
    A directory a killed run left hidden beside ``run_dir`` is restored first
    (:func:`wipcas.io.outdir.recover`)."""
    d = Path(run_dir)
    if not d.exists():
        recover(d, clean=False)
    if not d.is_dir():
        raise RunDirError(f"{d}: not a directory: is it a `wipcas sim` run directory?")
    mf = d / MANIFEST
    if not mf.is_file():
        raise RunDirError(f"{d}: no {MANIFEST}: not a complete `wipcas sim` run directory "
                          "(interrupted, damaged, or written by an older wipcas)")
    try:
        manifest = json.loads(mf.read_text(encoding="utf-8"))
        files = manifest["files"]
        assert manifest.get("format") == FORMAT and isinstance(files, dict)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AssertionError):
        raise RunDirError(f"{mf}: damaged manifest (expected format {FORMAT!r})") from None
    for name in ("trajectory.csv", "metrics.json"):
        if name not in files:
            raise RunDirError(f"{mf}: does not list {name}")
    for name, info in files.items():
        p = d / str(name)
        try:
            size, digest = int(info["bytes"]), str(info["sha256"])
        except (KeyError, TypeError, ValueError):
            raise RunDirError(f"{mf}: damaged entry for {name}") from None
        if not p.is_file():
            raise RunDirError(f"{p}: listed in {MANIFEST} but missing")
        if p.stat().st_size != size or _sha256(p) != digest:
            raise RunDirError(f"{p}: does not match {MANIFEST} (changed or damaged after the run)")
    return manifest


def read_run(run_dir) -> tuple[dict, dict]:
    """(columns, metrics) of a complete run directory (verified against its manifest)."""
    d = Path(run_dir)
    verify_run_dir(d)
    cols = read_csv(d / "trajectory.csv")
    try:
        metrics = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise RunDirError(f"{d / 'metrics.json'}: not valid JSON ({err})") from None
    if not isinstance(metrics, dict):
        raise RunDirError(f"{d / 'metrics.json'}: expected a JSON object")
    missing = [k for k in REQUIRED_METRICS if k not in metrics]
    if missing:
        raise RunDirError(f"{d / 'metrics.json'}: missing keys {missing}")
    return cols, metrics


# --------------------------------------------------------------------------- summary
def _num(x, fmt: str, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{fmt}}{unit}"


def summary_line(m: dict) -> str:
    """One line (no newline inside, whatever the scenario name holds)."""
    settle = "never" if m["settle_time_s"] is None else f"{m['settle_time_s']:.2f} s"
    pk = m["peak_torque"]
    what = m["message"] if m["message"] == m["outcome"] else f"{m['outcome']}: {m['message']}"
    text = (f"{m['scenario']} [{m['variant']}]: {what}; settle {settle}; "
            f"max|theta| {_num(m['max_abs_theta'], '.3f', ' rad')}; peak torque "
            f"L {_num(pk['left'], '.2f')} / R {_num(pk['right'], '.2f')} N m; "
            f"wall {_num(m['wall_time_s'], '.2f', ' s')}")
    return " ".join(text.split())
