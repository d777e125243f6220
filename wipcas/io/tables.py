"""Tables of a study directory (``wipcas mc`` runs.csv, ``wipcas roa`` roa.csv).

The directory itself is written atomically by :func:`wipcas.io.rundir.staged_dir`.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_rows(rows: list[dict], columns: list[str], path: Path) -> None:
    """CSV with ``columns``; None is an empty cell, floats are written exactly (repr)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r[c]) for c in columns])


def read_rows(path) -> list[dict]:
    """Rows of a table written by :func:`write_rows`: ``run`` as int, ``outcome`` as str,
    empty cells as None, everything else as float."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))

    def conv(k, v):
        if k == "outcome":
            return v
        if v == "":
            return None
        return int(v) if k == "run" else float(v)
    return [{k: conv(k, v) for k, v in r.items()} for r in rows]


def write_json(obj, path: Path) -> None:
    """Write ``obj`` as indented JSON to ``path`` (UTF-8; NaN and infinity are refused)."""
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")
