"""The scenario files shipped with wipcas (the repository's scenarios/, installed as the
package ``wipcas_scenarios``; see setup.py).

``--config`` takes a path; if no such file exists and the value is the name of a
shipped scenario (``paper``, ``vehicles/desktop``, with or without ``.toml``), that
file is used.  So an installed wipcas runs ``wipcas sim --config paper --out DIR``
from any directory, and ``wipcas scenarios --copy paper --out my.toml`` gives a copy
to edit.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

PACKAGE = "wipcas_scenarios"


def directory() -> Path | None:
    """The directory of the shipped scenarios (None if the package is not installed)."""
    try:
        return Path(str(resources.files(PACKAGE)))
    except (ModuleNotFoundError, NotADirectoryError):   # not installed (or a stale editable install)
        return None


def names() -> list[str]:
    """Names of the shipped scenarios, e.g. ``paper``, ``vehicles/desktop``."""
    d = directory()
    if d is None:
        return []
    return sorted(p.relative_to(d).with_suffix("").as_posix() for p in d.rglob("*.toml"))


def shipped(name: str) -> Path | None:
    """The shipped scenario file called ``name`` (``.toml`` optional), or None."""
    key = str(name).removesuffix(".toml")
    if key not in names():
        return None
    return directory() / f"{key}.toml"


def resolve(config: str | Path) -> Path:
    """``config`` as a path if that file exists, else the shipped scenario of that name,
    else the path unchanged (reading it then fails with a message naming it)."""
    path = Path(config)
    try:
        if path.is_file():
            return path
    except (OSError, ValueError):      # an unusable path: load_scenario reports it
        return path
    found = shipped(str(config))
    return found if found is not None else path
