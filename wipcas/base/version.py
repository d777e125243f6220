"""The installed wipcas version (the distribution's metadata, else pyproject.toml of a source
tree that is not installed); computed on first use, so that importing wipcas stays light."""
from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def version() -> str:
    """wipcas's version string ("unknown" if neither metadata nor pyproject.toml is found)."""
    from importlib import metadata
    try:
        return metadata.version("wipcas")
    except metadata.PackageNotFoundError:      # a source tree that is not installed
        import tomllib
        from pathlib import Path
        pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
        try:
            return tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"]
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "unknown"
