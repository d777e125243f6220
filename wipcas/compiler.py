"""CasADi functions -> C -> shared library, cached on disk, loaded with ``casadi.external``.

``compiled(functions, name)`` generates one C file holding ``functions`` (CasADi
``CodeGenerator``), compiles it with the system C compiler at ``-O3`` and returns the
loaded functions by name.  The library is cached under the cache directory
(``$WIPCAS_CACHE_DIR``, else ``$XDG_CACHE_HOME/wipcas``, else ``~/.cache/wipcas``), keyed
by a hash of the generated C, the wipcas and CasADi versions, the compiler and its flags,
so only the first use pays for compilation.  Writes are atomic (several processes may
compile the same library at once).

Without a C compiler (or if compilation fails) ``compiled`` returns None and prints one
line on stderr, once per process; the caller then runs the same functions on CasADi's
virtual machine.

Flags: ``-O3 -ffp-contract=off`` (no fused multiply-add, so the compiled functions give the
same numbers as the virtual machine up to the order of libm calls) and hidden visibility
for the helper functions so that they can be inlined.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

FLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden",
         "-DGCC_HASCLASSVISIBILITY")
ENV_CACHE = "WIPCAS_CACHE_DIR"
ENV_CC = "WIPCAS_CC"            # compiler to use; "none" forces the virtual machine

_warned = False
_loaded: dict[str, dict[str, ca.Function]] = {}


def cache_dir() -> Path:
    """The directory of the compiled libraries."""
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wipcas"


def compiler() -> str | None:
    """The C compiler (``$WIPCAS_CC``, else ``cc``/``gcc``/``clang`` on PATH), or None."""
    want = os.environ.get(ENV_CC)
    if want is not None:
        return None if want.lower() in ("", "none") else shutil.which(want)
    for cc in ("cc", "gcc", "clang"):
        path = shutil.which(cc)
        if path:
            return path
    return None


def _version() -> str:
    from . import __version__
    return __version__


def _note(msg: str) -> None:
    global _warned
    if not _warned:
        print(f"wipcas: {msg}; running on CasADi's virtual machine (slower, same results)",
              file=sys.stderr)
        _warned = True


def generate(functions: list[ca.Function], name: str) -> str:
    """C source of ``functions`` in one file (CasADi CodeGenerator)."""
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + os.sep)
        return (Path(tmp) / f"{name}.c").read_text()


def library_key(source: str, cc: str) -> str:
    h = hashlib.sha256()
    for part in (source, _version(), ca.__version__, cc, " ".join(FLAGS)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def compiled(functions: list[ca.Function], name: str) -> dict[str, ca.Function] | None:
    """{function name: compiled external Function}, or None (virtual machine; noted once)."""
    cc = compiler()
    if cc is None:
        _note("no C compiler found")
        return None
    source = generate(functions, name)
    key = library_key(source, cc)
    if key in _loaded:
        return _loaded[key]
    lib = cache_dir() / f"{name}_{key}.so"
    if not lib.is_file():
        try:
            _build(source, name, cc, lib)
        except (OSError, RuntimeError) as err:
            _note(f"compiling the closed loop failed ({str(err).splitlines()[0][:160]})")
            return None
    out = {f.name(): ca.external(f.name(), str(lib)) for f in functions}
    _loaded[key] = out
    return out


def _build(source: str, name: str, cc: str, lib: Path) -> None:
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        so = Path(tmp) / lib.name
        r = subprocess.run([cc, *FLAGS, str(src), "-o", str(so), "-lm"],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{cc} exited with {r.returncode}: {r.stderr.strip()[:400]}")
        os.replace(so, lib)      # atomic: a concurrent reader sees the old or the new file
