"""CasADi functions -> C -> shared library, cached on disk, loaded with ``casadi.external``.

``compiled(functions, name)`` generates one C file holding ``functions`` (CasADi
``CodeGenerator``), compiles it with the system C compiler at ``-O3`` and returns the
loaded functions by name.  The library is cached under the cache directory
(``$WIPCAS_CACHE_DIR``, else ``$XDG_CACHE_HOME/wipcas``, else ``~/.cache/wipcas``), keyed
by a hash of the generated C, the wipcas and CasADi versions, the compiler and its flags,
so only the first use pays for compilation.

Without a C compiler (or if compilation fails) ``compiled`` returns None and prints one
line on stderr, once per process; the caller then runs the same functions on CasADi's
virtual machine.

Flags: ``-O3 -ffp-contract=off`` (no fused multiply-add, so the compiled functions give the
same numbers as the virtual machine up to the order of libm calls) and hidden visibility
for the helper functions so that they can be inlined.

Integrity (issue 14).  The cache is an optimisation, so no fault in it fails a run:

* Every entry ``NAME_KEY.so`` has a sidecar ``NAME_KEY.so.sha256`` (JSON: sha256, size and
  key of the library), written after the library was compiled, load-tested and renamed
  into place.  Before ``casadi.external`` opens an entry, its size and SHA-256 are checked
  against the sidecar; a truncated, empty, random or foreign library, or a missing or
  mismatched sidecar, is removed and rebuilt, with one line on stderr.  (Only the check
  runs before ``dlopen``: a library truncated *while* a process has it mapped still
  faults that process with SIGBUS -- no check can prevent that.)
* A fresh build is load-tested in a child process (``dlopen`` and every expected symbol,
  via ctypes) before it enters the cache, so a compiler that exits 0 but writes garbage
  never poisons the cache: the run uses the virtual machine, with one line.
* The compiler runs in its own process group under a timeout of ``$WIPCAS_CC_TIMEOUT``
  seconds (default 120); on expiry the whole group is killed and the run uses the
  virtual machine, with one line.
* Writes into the cache are atomic: the library and then its sidecar are written to
  temporary files in the cache directory and renamed into place, under a per-entry lock
  file (``fcntl.flock``), so concurrent processes neither see nor commit half an entry.
* An operating-system error on the cache directory (not writable, disk full, file too
  large, a name or path too long, ...) prints one line naming the path and the error;
  the run continues on the virtual machine.
* ``_loaded`` (the libraries loaded by this process) is only used while the file on disk
  is the one that was loaded (same device, inode, size and mtime); otherwise the entry is
  checked, rebuilt if needed, and loaded afresh.
"""
from __future__ import annotations

import errno
import hashlib
import itertools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from wipcas.base.hashing import sha256_file

FLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared", "-fvisibility=hidden",
         "-DGCC_HASCLASSVISIBILITY")
ENV_CACHE = "WIPCAS_CACHE_DIR"
ENV_CC = "WIPCAS_CC"            # compiler to use; "none" forces the virtual machine
ENV_CC_TIMEOUT = "WIPCAS_CC_TIMEOUT"
#: seconds a compilation may take (``$WIPCAS_CC_TIMEOUT`` overrides it)
CC_TIMEOUT_DEFAULT = 120.0
#: seconds the child process that load-tests a fresh library may take
LOAD_TEST_TIMEOUT = 60.0
SIDECAR_SUFFIX = ".sha256"


@dataclass
class _Loaded:
    functions: dict
    ident: tuple | None        # (device, inode, size, mtime) of the file that was loaded


class BuildError(RuntimeError):
    """Compiling or load-testing a library failed (the message is one line)."""


_warned = False
_timeout_warned = False
_loaded: dict[tuple, _Loaded] = {}   # (key, loader) -> what was loaded
_opened: set[str] = set()       # cache paths this process has dlopened at least once
_aliases = itertools.count()
_lock = threading.RLock()       # one compiled() at a time in a process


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
    from wipcas.base.version import version
    return version()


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
        text = (Path(tmp) / f"{name}.c").read_text()
    # CasADi does not report a failed write (disk full, file size limit): check the file
    if cg.dump() not in text or not text.endswith("#endif\n"):
        raise BuildError(f"CasADi wrote an incomplete C file in {tmp} (disk full or file size "
                         "limit?)")
    return text


def library_key(source: str, cc: str) -> str:
    """Cache key of a compiled library: a hash of the C ``source``, the wipcas and CasADi
    versions, the compiler ``cc`` and the flags."""
    h = hashlib.sha256()
    for part in (source, _version(), ca.__version__, cc, " ".join(FLAGS)):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]



def cc_timeout() -> float:
    """Seconds a compilation may take: ``$WIPCAS_CC_TIMEOUT`` (a positive number), else
    CC_TIMEOUT_DEFAULT.  A bad value is named in one line and the default is used."""
    global _timeout_warned
    raw = os.environ.get(ENV_CC_TIMEOUT)
    if raw is None or not raw.strip():
        return CC_TIMEOUT_DEFAULT
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if math.isfinite(value) and value > 0:
        return value
    if not _timeout_warned:
        _say(f"{ENV_CC_TIMEOUT} = {raw!r}: must be a positive number of seconds; "
             f"using {CC_TIMEOUT_DEFAULT:g}")
        _timeout_warned = True
    return CC_TIMEOUT_DEFAULT


def _say(msg: str) -> None:
    print(f"wipcas: {msg}", file=sys.stderr)


def sidecar(lib: Path) -> Path:
    """The checksum sidecar of a cached library (``NAME.so.sha256``)."""
    return lib.with_name(lib.name + SIDECAR_SUFFIX)


def compiled(functions: list[ca.Function], name: str) -> dict[str, ca.Function] | None:
    """{function name: compiled external Function}, or None (virtual machine; noted once).

    A damaged cache entry is removed and rebuilt (one line); a failed, garbled or timed-out
    compilation and any operating-system error on the cache give None (one line, once)."""
    return _compiled(functions, name, "", [f.name() for f in functions], _load)


def compiled_native(functions: list[ca.Function], name: str, extra_source: str,
                    symbols: list[str], source_filter=None, libs: tuple[str, ...] = (),
                    quiet: bool = False):
    """A ``ctypes.CDLL`` of ``functions`` (CasADi C) followed by ``extra_source`` (hand
    written C calling them, e.g. the dopri5 driver), exporting ``symbols``; or None.
    ``source_filter``: a function of the CasADi C text that returns the text to compile
    (before ``extra_source`` is appended); ``libs``: more libraries to link (e.g.
    ``("-lmvec",)``, before ``-lm``; part of the key); ``quiet``: a failed build gives None
    without the note (the caller has another build to try).

    The same cache, key, checksum sidecar, child load test, timeout and fallback rules
    as :func:`compiled` apply (the key hashes the whole C text)."""
    return _compiled(functions, name, extra_source, list(symbols), _load_native, source_filter,
                     tuple(libs), quiet)


def _compiled(functions, name, extra_source, names, load, source_filter=None, libs=(),
              quiet=False):
    cc = compiler()
    if cc is None:
        _note("no C compiler found")
        return None
    lib = None
    with _lock:
        try:
            source = generate(functions, name)
            if source_filter is not None:
                source = source_filter(source)
            source += extra_source
            key = library_key(source, cc if not libs else cc + "\0" + " ".join(libs))
            try:
                lib = cache_dir() / f"{name}_{key}.so"
            except RuntimeError as err:             # Path.home() without a home directory
                _note(f"no compile cache directory ({err}); set {ENV_CACHE}")
                return None
            return _cached(source, name, key, names, cc, lib, load, libs)
        except BuildError as err:
            if not quiet:
                _note(str(err))
        except OSError as err:
            where = err.filename or (lib.parent if lib is not None else tempfile.gettempdir())
            _note(f"compile cache {where}: {_os_error(err)}")
        return None


def _os_error(err: OSError) -> str:
    if err.errno is not None and err.strerror:
        return f"{err.strerror} ({errno.errorcode.get(err.errno, err.errno)})"
    return str(err).splitlines()[0][:200] if str(err) else type(err).__name__


def _identity(path: Path) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _refresh_entry(lib: Path, key: str, build) -> None:
    """With the entry's lock held: check the cached library ``lib`` against its sidecar and,
    if it is missing or damaged (one line for a damaged one), remove it and ``build()`` it."""
    problem = check_entry(lib, key)
    if problem is not None:
        if problem != "missing":
            _say(f"compile cache entry {lib}: {problem}; removed, rebuilding it")
        _remove_entry(lib)
        build()


def _cached(source, name, key, names, cc, lib: Path, load, libs=()):
    hit = _loaded.get((key, load))
    if hit is not None:
        if hit.ident is not None and _identity(lib) == hit.ident:
            return hit.functions
        del _loaded[(key, load)]        # the file changed (removed, rebuilt, damaged): check it again
    with _entry_lock(lib):
        _refresh_entry(lib, key, lambda: _build(source, name, cc, lib, names, key, libs))
        ident = _identity(lib)
        try:
            out = load(lib, names)
        except (RuntimeError, OSError) as err:
            _remove_entry(lib)
            raise BuildError(f"loading {lib} failed ({_first_line(err)}); removed it") from None
    _loaded[(key, load)] = _Loaded(out, ident)
    return out


def _first_line(err) -> str:
    lines = [ln for ln in str(err).splitlines() if ln.strip()]
    return lines[-1][:200] if lines else type(err).__name__


def check_entry(lib: Path, key: str) -> str | None:
    """None if ``lib`` matches its sidecar (size, SHA-256 and key); "missing" if there is no
    library; else what is wrong with the entry."""
    if not lib.is_file():
        if lib.exists():
            return "not a regular file"
        return "missing"
    car = sidecar(lib)
    try:
        meta = json.loads(car.read_text())
        want_sha, want_size, want_key = meta["sha256"], meta["size"], meta["key"]
    except FileNotFoundError:
        return "no checksum sidecar"
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        return f"unreadable checksum sidecar {car.name}"
    if want_key != key:
        return f"checksum sidecar of another key ({str(want_key)[:40]!r})"
    size = lib.stat().st_size
    if size != want_size:
        return f"size {size} bytes, the checksum sidecar says {want_size}"
    if _sha256(lib) != want_sha:
        return "SHA-256 differs from its checksum sidecar"
    return None


_sha256 = sha256_file


def _remove_entry(lib: Path) -> None:
    for path in (sidecar(lib), lib):       # sidecar first: a library never looks verified
        try:
            path.unlink()
        except FileNotFoundError:
            pass


@contextmanager
def _entry_lock(lib: Path):
    """An exclusive ``flock`` on ``.NAME.so.lock`` while an entry is checked, built and
    loaded.  Where no lock can be taken (read-only cache, no flock), or another process
    holds it beyond the compile timeout, the entry is handled without it."""
    lib.parent.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
        fd = os.open(lib.parent / f".{lib.name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield
        return
    try:
        deadline = time.monotonic() + cc_timeout() + LOAD_TEST_TIMEOUT + 30.0
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.05)
            except OSError:
                break
        yield
    finally:
        os.close(fd)                    # releases the lock


def _build(source: str, name: str, cc: str, lib: Path, names: list[str], key: str,
           libs: tuple[str, ...] = ()) -> None:
    """Compile into a temporary directory beside ``lib``, load-test the library in a child
    process, rename it into place, then write its sidecar (also temp file + rename)."""
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        so = Path(tmp) / lib.name
        _run_compiler([cc, *FLAGS, str(src), "-o", str(so), *libs, "-lm"], cc, lib)
        _load_test(so, names, cc)
        meta = {"sha256": _sha256(so), "size": so.stat().st_size, "key": key}
        car = Path(tmp) / sidecar(lib).name
        car.write_text(json.dumps(meta) + "\n")
        os.replace(so, lib)      # atomic: a concurrent reader sees the old or the new file
        try:
            os.replace(car, sidecar(lib))
        except OSError:
            _remove_entry(lib)
            raise


def _run_compiler(argv: list[str], cc: str, lib: Path) -> None:
    """Run the compiler in its own process group; kill the whole group on timeout (or on
    any exception, e.g. KeyboardInterrupt), so no cc1/as/ld is left behind."""
    timeout = cc_timeout()
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, errors="replace",
                            start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise BuildError(f"the C compiler {cc} did not finish within {timeout:g} s "
                         f"({ENV_CC_TIMEOUT}); it was stopped") from None
    except BaseException:
        _kill_group(proc)
        raise
    if proc.returncode != 0:
        raise BuildError(f"compiling {lib} failed ({cc} exited with "
                         f"{proc.returncode}: {_compiler_complaint(err)})")


#: what the compiler says when the disk is the problem (then that line is the one shown)
_OS_TROUBLE = tuple(os.strerror(e) for e in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EIO,
                                              errno.EROFS, errno.EACCES, errno.ENAMETOOLONG)
                    ) + ("File size limit exceeded",)


def _compiler_complaint(stderr: str) -> str:
    """The one line of a compiler's stderr worth showing: one naming an operating-system
    error (disk full, file too large, ...), else the first error, else the last line."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    if not lines:
        return "no message"
    for pick in ([ln for ln in lines if any(t in ln for t in _OS_TROUBLE)],
                 [ln for ln in lines if "error" in ln.lower()], lines[-1:]):
        if pick:
            return pick[0][:300]
    return lines[-1][:300]


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:     # a grandchild left the group and holds the pipes
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
        proc.wait()


_LOAD_TEST = ("import ctypes, sys\n"
              "lib = ctypes.CDLL(sys.argv[1])\n"
              "missing = [n for n in sys.argv[2:] if not hasattr(lib, n)]\n"
              "sys.exit('missing symbols: ' + ' '.join(missing) if missing else 0)\n")


def _load_test(so: Path, names: list[str], cc: str) -> None:
    """dlopen the fresh library and look up every function in a child process: a library
    that is garbage (or faults when loaded) never enters the cache."""
    try:
        r = subprocess.run([sys.executable, "-I", "-S", "-c", _LOAD_TEST, str(so), *names],
                           stdin=subprocess.DEVNULL, capture_output=True, text=True,
                           errors="replace", timeout=LOAD_TEST_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise BuildError(f"the library {cc} wrote did not load within {LOAD_TEST_TIMEOUT:g} s; "
                         "not cached") from None
    if r.returncode != 0:
        why = (f"killed by signal {-r.returncode}" if r.returncode < 0 else
               _first_line(r.stderr) if r.stderr.strip() else f"exit {r.returncode}")
        raise BuildError(f"the library {cc} wrote does not load ({why}); not cached")


def _load(lib: Path, names: list[str]) -> dict[str, ca.Function]:
    """``casadi.external`` of every function.  A path this process has opened before is
    loaded through a fresh copy: ``dlopen`` of the same name would return the old mapping."""
    if str(lib) not in _opened:
        out = {n: ca.external(n, str(lib)) for n in names}
        _opened.add(str(lib))
        return out
    tmp = tempfile.mkdtemp(prefix="wipcas-load-")
    try:
        alias = Path(tmp) / f"{next(_aliases)}_{lib.name}"
        shutil.copyfile(lib, alias)
        return {n: ca.external(n, str(alias)) for n in names}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _load_native(lib: Path, names: list[str]):
    """``ctypes.CDLL`` of ``lib`` (through a fresh copy if this process opened the path
    before: ``dlopen`` of the same name would return the old mapping)."""
    import ctypes
    if str(lib) not in _opened:
        out = ctypes.CDLL(str(lib))
        _opened.add(str(lib))
    else:
        tmp = tempfile.mkdtemp(prefix="wipcas-load-")
        try:
            alias = Path(tmp) / f"{next(_aliases)}_{lib.name}"
            shutil.copyfile(lib, alias)
            out = ctypes.CDLL(str(alias))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    missing = [n for n in names if not hasattr(out, n)]
    if missing:
        raise RuntimeError(f"missing symbols {' '.join(missing)}")
    return out


def reset() -> None:
    """Forget this process's compiler state (the once-only notes and the loaded libraries;
    the paths already dlopened stay known, so a reload goes through a fresh copy).  For
    tests, instead of patching the module's globals."""
    global _warned, _timeout_warned
    with _lock:
        _warned = _timeout_warned = False
        _loaded.clear()


# --------------------------------------------------------------------------- C sources
def compiled_library(sources, name: str, flags: tuple[str, ...], symbols) -> Path:
    """Compile the C files ``sources`` (``(file name, text)`` pairs; the headers among them
    are found with ``-I``) with ``flags`` into one shared library in the cache and return
    its path (for ``ctypes``); issue 17's firmware library.

    The same machinery as :func:`compiled`: the key hashes every file, the flags, the
    compiler and the versions; the entry has a checksum sidecar checked before use (a
    damaged entry is removed and rebuilt, one line); a fresh build runs under the compiler
    timeout in its own process group and is load-tested (every name of ``symbols``) in a
    child process before it enters the cache; writes are atomic under the entry lock.
    Unlike :func:`compiled` there is no virtual machine to fall back on: every failure is a
    :class:`BuildError` with one line (no compiler, compiler error or timeout, a library
    that does not load, an operating-system error on the cache)."""
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler found (install gcc, or name one in $WIPCAS_CC)")
    sources = tuple(sorted((str(n), str(t)) for n, t in sources))
    flags = tuple(flags)
    blob = "\0".join(f"{n}\0{t}" for n, t in sources)
    key = library_key(blob, cc + "\0" + " ".join(flags))
    lib = None
    with _lock:
        try:
            lib = cache_dir() / f"{name}_{key}.so"
            with _entry_lock(lib):
                _refresh_entry(lib, key, lambda: _build_sources(sources, name, cc, flags, lib,
                                                                list(symbols), key))
        except RuntimeError as err:            # Path.home() without a home directory
            if isinstance(err, BuildError):
                raise
            raise BuildError(f"no compile cache directory ({err}); set {ENV_CACHE}") from None
        except OSError as err:
            where = err.filename or (lib.parent if lib is not None else tempfile.gettempdir())
            raise BuildError(f"compile cache {where}: {_os_error(err)}") from None
    return lib


def _build_sources(sources, name, cc, flags, lib: Path, symbols: list[str], key: str) -> None:
    """:func:`_build` for several files: compile and link them in a temporary directory
    beside ``lib``, load-test, rename into place, write the sidecar."""
    with tempfile.TemporaryDirectory(dir=lib.parent, prefix=".build-") as tmp:
        srcs = []
        for fname, text in sources:
            path = Path(tmp) / fname
            path.write_text(text)
            if fname.endswith(".c"):
                srcs.append(str(path))
        so = Path(tmp) / lib.name
        _run_compiler([cc, *flags, "-fPIC", "-shared", "-I", tmp, *srcs, "-o", str(so), "-lm"],
                      cc, lib)
        _load_test(so, symbols, cc)
        meta = {"sha256": _sha256(so), "size": so.stat().st_size, "key": key}
        car = Path(tmp) / sidecar(lib).name
        car.write_text(json.dumps(meta) + "\n")
        os.replace(so, lib)
        try:
            os.replace(car, sidecar(lib))
        except OSError:
            _remove_entry(lib)
            raise
