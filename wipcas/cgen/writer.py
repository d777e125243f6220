"""Writing CasADi functions as C files with a descriptive header block.

``write_c`` runs CasADi's CodeGenerator (through :mod:`wipcas.cgen.c_precision`,
double or genuine single precision), prefixes the header comment and makes the
entry points warning-free under ``-Wall -Wextra -Werror`` (see
:func:`void_unused_parameters`).  Files are written into a temporary directory
first and moved into place with ``os.replace``, so a reader never sees a
half-written file.
"""
from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from wipcas.cgen import c_precision

__all__ = ["c_comment", "void_unused_parameters", "write_c", "write_text"]

# a function definition at the start of a line: "<type> name(<params>) {"
_DEF_RE = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )*[A-Za-z_][\w ]*?[ *]+(\w+)\(([^()]*)\)\s*\{[ \t]*\n",
                     re.M)


def c_comment(lines) -> str:
    """``/* ... */`` block, one `` * `` line per entry (trailing blanks removed)."""
    return "/*\n" + "".join(f" * {ln}".rstrip() + "\n" for ln in lines) + " */\n"


def void_unused_parameters(src: str) -> str:
    """Add ``(void)p;`` for every parameter ``p`` a function body does not use.

    CasADi's entry points and helpers (``int f(const casadi_real** arg,
    casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``,
    ``void f_release(int mem)`` ...) keep a fixed signature whether or not the
    body needs ``iw``/``w``/``mem``, so ``-Wextra`` reports unused parameters.
    CasADi has no option against it; ``(void)p;`` as the first statement is the
    portable C idiom, costs nothing and is idempotent.
    """
    out, pos = [], 0
    for m in _DEF_RE.finditer(src):
        start = m.end()
        depth, i = 1, start
        while depth:
            depth += {"{": 1, "}": -1}.get(src[i], 0)
            i += 1
        body = src[start:i]
        params = [re.findall(r"\w+", prm)[-1] for prm in m.group(2).split(",")
                  if prm.strip() and prm.strip() != "void"]
        unused = [p for p in params if not re.search(rf"\b{p}\b", body)]
        out.append(src[pos:start])
        if unused:
            out.append("  " + " ".join(f"(void){p};" for p in unused) + "\n")
        pos = start
    out.append(src[pos:])
    return "".join(out)


def current_umask() -> int:
    """The process's umask, read without changing it where /proc allows (Linux), else by the
    classic set-and-restore."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same directory).  The file
    gets the mode an ordinary ``open(path, "w")`` would give it, 0666 less the umask (0644
    under umask 022): mkstemp's 0600 would make generated sources private (issue 20, B7)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def write_c(functions, name: str, outdir: Path, precision: str, header_lines) -> list[Path]:
    """``outdir/<name>.c`` and ``.h`` for ``functions``, each starting with the header block.

    The C compiles with ``gcc -std=c99 -Wall -Wextra -Werror`` (no -Wno-... flags)."""
    outdir = Path(outdir)
    head = c_comment(header_lines)
    with tempfile.TemporaryDirectory() as tmp:
        c_tmp, h_tmp = c_precision.generate_c(functions, name, tmp, precision=precision)
        c_text = void_unused_parameters(c_tmp.read_text())
        h_text = h_tmp.read_text()
    return [write_text(outdir / f"{name}.c", head + c_text),
            write_text(outdir / f"{name}.h", head + h_text)]
