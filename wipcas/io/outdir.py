"""Where outputs go, and what wipcas may replace there.

    check_out_dir(out)     -> Path  a directory wipcas may (re)write; OutputError / IOFault
    staged_dir(out)        (context) stage beside ``out``, then swap into place
    check_out_file(path)   -> Path  a file wipcas may (re)write
    write_text_atomic(path, text, kind, command) -> Path
    recover(out)           restore / clean what a killed run left beside ``out``

The replace rule.  A directory is replaced only when it is empty, or when its
``manifest.json`` says wipcas wrote it (``format`` ``wipcas-run/...``) and lists
exactly the files present, with the same sizes and SHA-256.  A file is replaced
only when its first line is wipcas's header (:data:`HEADERS`).  A symbolic link
is never replaced.  Anything else is refused (:class:`OutputError`, exit 2),
naming the first foreign file.

The swap.  A staging directory ``.OUT.tmp-*`` beside ``OUT`` holds an owner
record (:data:`OWNER`: pid, host, process start time, boot id) from its creation.
On Linux ``renameat2(RENAME_EXCHANGE)`` exchanges it with an existing ``OUT``, so
that ``OUT`` always exists; elsewhere ``OUT`` is renamed to ``.OUT.old-*`` and the
staging directory to ``OUT``.  SIGINT, SIGTERM and SIGHUP are blocked meanwhile.
Whatever a SIGKILL leaves is found by :func:`recover` (on the next run, and by
readers): an ``.OUT.old-*`` whose ``OUT`` is absent is restored if its manifest
verifies; ``.OUT.tmp-*``/``.OUT.old-*`` whose owner record names a dead process of
this host are removed.  Nothing without such a record is ever removed.

Operating-system errors while writing (disk full, file too large, I/O error,
name too long) raise :class:`IOFault` (exit 74) naming the path; the staging
directory is removed and an earlier result stays as it was.
"""
from __future__ import annotations

import ctypes
import errno
import json
import os
import shutil
import signal
import socket
import stat
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

from wipcas.base.hashing import sha256_file
from wipcas.base.errors import IOFault, OutputError

MANIFEST = "manifest.json"
FORMAT = "wipcas-run/1"
#: the owner record inside a staging directory (never listed in a manifest)
OWNER = ".wipcas-staging"
#: first line of every file wipcas writes outside a run directory, by kind
HEADERS = {
    "toml": "# written by wipcas {command}; wipcas may overwrite this file while this line is first",
    "md": "<!-- written by wipcas {command}; wipcas may overwrite this file while this line is "
          "first -->",
}
_MARKERS = ("# written by wipcas ", "<!-- written by wipcas ")
#: errors of the system, not of the input: exit 74 even when found by a check
IO_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.ENAMETOOLONG,
                       errno.EMFILE, errno.ENFILE})
_SIGNALS = tuple(getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, s))


# --------------------------------------------------------------------------- errors
def _describe(err: OSError) -> str:
    name = errno.errorcode.get(err.errno or 0)
    text = err.strerror or str(err)
    return f"{text} ({name})" if name else text


def os_fault(err: OSError, what: str, path, always_io: bool = False) -> Exception:
    """The one-line error for ``err`` at ``path``: IOFault (exit 74) for a system fault
    (or any errno when ``always_io``: the location had been checked), else OutputError."""
    msg = f"{what}: cannot write {path}: {_describe(err)}"
    if always_io or err.errno in IO_ERRNOS:
        return IOFault(msg)
    return OutputError(msg)


def _shown(p, staging: Path | None, out: Path) -> str:
    """``p`` as the user sees it: a file in the staging directory by its final name."""
    if p is None:
        return str(out)
    p = str(p)
    if staging is not None and (p == str(staging) or p.startswith(str(staging) + os.sep)):
        return str(out) + p[len(str(staging)):]
    return p


# --------------------------------------------------------------------------- manifests
sha256 = sha256_file


def _fsync(path: Path, directory: bool = False) -> None:
    """fsync ``path``; an error names it."""
    try:
        fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(path)) from None
    try:
        os.fsync(fd)
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(path)) from None
    finally:
        os.close(fd)


def write_manifest(d: Path) -> dict:
    """manifest.json of every file in ``d`` (written last; every file fsynced)."""
    from wipcas.base.version import version
    __version__ = version()
    entries = sorted(p for p in d.iterdir() if p.is_file() and p.name not in (MANIFEST, OWNER))
    files = {}
    for p in entries:
        _fsync(p)
        files[p.name] = {"bytes": p.stat().st_size, "sha256": sha256(p)}
    manifest = {"format": FORMAT, "wipcas_version": __version__, "files": files}
    with open(d / MANIFEST, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(manifest, indent=2) + "\n")
        fh.flush()
        try:
            os.fsync(fh.fileno())
        except OSError as err:
            raise OSError(err.errno, err.strerror, str(d / MANIFEST)) from None
    return manifest


def foreign(d: Path, ignore=()) -> str | None:
    """None if the directory ``d`` may be replaced (empty, or exactly what its wipcas
    manifest lists); else why not, naming the first foreign file.  ``ignore``: names
    not looked at."""
    names = sorted(e.name for e in os.scandir(d) if e.name not in ignore)
    if not names:
        return None
    if MANIFEST not in names:
        return f"holds {names[0]!r} and no {MANIFEST}: not a directory wipcas wrote"
    try:
        manifest = json.loads((d / MANIFEST).read_text(encoding="utf-8"))
        files = manifest["files"]
        fmt = manifest["format"]
        assert isinstance(fmt, str) and fmt.startswith("wipcas-run/") and isinstance(files, dict)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AssertionError):
        return f"its {MANIFEST} is not one wipcas wrote (format {FORMAT!r} expected)"
    for name in names:
        if name == MANIFEST:
            continue
        p = d / name
        if name == OWNER:
            return f"another wipcas is writing it ({p} names a live process)"
        if name not in files:
            return f"holds {name!r}, which its {MANIFEST} does not list (not written by wipcas)"
        if p.is_symlink() or not p.is_file():
            return f"{name!r} is not a regular file"
        info = files[name]
        try:
            same = p.stat().st_size == int(info["bytes"]) and sha256(p) == str(info["sha256"])
        except (KeyError, TypeError, ValueError):
            return f"its {MANIFEST} has a damaged entry for {name!r}"
        if not same:
            return f"{name!r} was changed after wipcas wrote it (differs from {MANIFEST})"
    missing = sorted(set(map(str, files)) - set(names))
    if missing:
        return f"{missing[0]!r}, listed in its {MANIFEST}, is missing (changed after wipcas wrote it)"
    return None


# --------------------------------------------------------------------------- owner records
def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def _start_time(pid: int) -> int | None:
    """Start time of process ``pid`` (clock ticks after boot; Linux), None if unknown."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
        return int(text[text.rindex(")") + 2:].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def owner_record(aside: str, pid: int | None = None) -> dict:
    """The owner record of a staging directory made by process ``pid`` (default: this one);
    ``aside``: the name (beside OUT) that holds the earlier OUT during the swap."""
    pid = os.getpid() if pid is None else pid
    return {"pid": pid, "host": socket.gethostname(), "started": _start_time(pid),
            "boot": _boot_id(), "aside": aside}


def _write_owner(d: Path, aside: str) -> None:
    with open(d / OWNER, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(owner_record(aside)) + "\n")


def _read_owner(d: Path) -> dict | None:
    try:
        rec = json.loads((d / OWNER).read_text(encoding="utf-8"))
        return rec if isinstance(rec, dict) and isinstance(rec.get("pid"), int) else None
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def owner_dead(rec: dict | None) -> bool:
    """True only if ``rec`` provably names a process of this host that no longer runs
    (gone, its pid reused by a later process, or the host rebooted since)."""
    if not rec or rec.get("host") != socket.gethostname():
        return False
    if rec.get("boot") and _boot_id() and rec["boot"] != _boot_id():
        return True
    pid = rec["pid"]
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:      # alive, someone else's
        pass
    except OSError:
        return False
    started = rec.get("started")
    now = _start_time(pid)
    return started is not None and now is not None and now != started


def _remove_owned(d: Path) -> None:
    """Remove a directory of ours, its owner record last (so that a kill meanwhile still
    leaves it provably ours)."""
    try:
        for e in os.scandir(d):
            if e.name == OWNER:
                continue
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path, ignore_errors=True)
            else:
                os.unlink(e.path)
        (d / OWNER).unlink(missing_ok=True)
        os.rmdir(d)
    except OSError:
        pass


# --------------------------------------------------------------------------- recovery
def _siblings(out: Path) -> list[Path]:
    """``.OUT.tmp-*`` and ``.OUT.old-*`` directories beside ``out``."""
    prefixes = (f".{out.name}.tmp-", f".{out.name}.old-")
    try:
        return sorted(Path(e.path) for e in os.scandir(out.parent)
                      if e.name.startswith(prefixes) and e.is_dir(follow_symlinks=False))
    except OSError:
        return []


def recover(out, clean: bool = True) -> None:
    """Undo what a killed wipcas left at ``out``: restore the earlier directory if ``out``
    is absent and a ``.OUT.old-*`` beside it verifies; with ``clean``, also remove the
    staging leftovers whose owner record names a dead process of this host.  Best effort:
    never raises for an OS error."""
    out = Path(os.path.abspath(os.fspath(out)))
    try:
        _recover(out, clean)
    except OSError:
        pass


def _recover(out: Path, clean: bool) -> None:
    if not out.parent.is_dir():
        return
    if clean and out.is_dir() and not out.is_symlink():
        rec = _read_owner(out)            # killed between the swap and moving the record
        if rec is not None and owner_dead(rec):
            aside = out.parent / str(rec.get("aside", ""))
            if aside in _siblings(out):   # the earlier directory, moved aside by the swap
                _remove_owned(aside)
            (out / OWNER).unlink(missing_ok=True)
    if not os.path.lexists(out):          # killed between the two renames of the fallback
        olds = [d for d in _siblings(out) if d.name.startswith(f".{out.name}.old-")
                and (not (d / OWNER).exists() or owner_dead(_read_owner(d)))]
        olds = [d for d in olds if _verifies(d)]
        if olds:
            best = max(olds, key=lambda d: d.stat().st_mtime)
            os.rename(best, out)
            (out / OWNER).unlink(missing_ok=True)
    if clean:
        for d in _siblings(out):
            if owner_dead(_read_owner(d)):
                _remove_owned(d)


def _verifies(d: Path) -> bool:
    """A complete directory wipcas wrote (ignoring a stale owner record)."""
    try:
        return (d / MANIFEST).is_file() and foreign(d, ignore=(OWNER,)) is None
    except OSError:
        return False


# --------------------------------------------------------------------------- directories
def _validate(out_dir, what: str, kind: str) -> Path:
    if out_dir is None or str(out_dir).strip() == "":
        raise OutputError(f'{what} = "": must name a {kind} (an empty path would write '
                          "into the current directory)")
    if "\x00" in str(out_dir):
        raise OutputError(f"{what} = {str(out_dir)!r}: must not contain a NUL character")
    return Path(os.path.abspath(os.fspath(out_dir)))


def _existing_ancestor(p: Path, what: str, shown) -> Path:
    anc = p.parent
    while not os.path.lexists(anc):
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{what} = {shown}: {anc} is not a directory")
    return anc


def _makedirs(d: Path) -> list[Path]:
    """Create ``d`` and its missing ancestors; returns those created (outermost first).
    On failure removes what it created and raises."""
    missing = []
    p = d
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    made = []
    try:
        for m in reversed(missing):
            os.mkdir(m)
            made.append(m)
    except OSError:
        _unmake(made)
        raise
    return made


def _unmake(made: list[Path]) -> None:
    for m in reversed(made):
        try:
            os.rmdir(m)
        except OSError:
            pass


def check_out_dir(out_dir, what: str = "--out") -> Path:
    """Check, before a run, that ``out_dir`` may be written: new, empty, or a directory
    wipcas wrote and nobody changed since (:func:`foreign`); not a symlink; every existing
    ancestor a writable directory (a staging directory is created beside it and removed
    again: the real test).  Also recovers what a killed run left (:func:`recover`).
    Returns the absolute path; OutputError (exit 2) or IOFault (exit 74) otherwise."""
    out = _validate(out_dir, what, "directory")
    try:
        recover(out)
        if os.path.islink(out):
            raise OutputError(f"{what} = {out_dir}: is a symbolic link (to {os.readlink(out)}); "
                              "wipcas never replaces a symlink: name the directory itself")
        if os.path.lexists(out):
            if not out.is_dir():
                raise OutputError(f"{what} = {out_dir}: exists and is not a directory")
            why = foreign(out)
            if why is not None:
                raise OutputError(f"{what} = {out_dir}: not replaced: {why}; wipcas replaces "
                                  "only an empty directory or one it wrote: choose a new or "
                                  "empty directory")
        _existing_ancestor(out, what, out_dir)
        made = _makedirs(out.parent)
        try:
            probe = tempfile.mkdtemp(prefix=f".{out.name}.check-", dir=out.parent)
            os.rmdir(probe)
        except OSError:
            _unmake(made)
            raise
    except OSError as err:
        hidden = err.filename is None or Path(str(err.filename)).name.startswith(f".{out.name}.")
        raise os_fault(err, f"{what} = {out_dir}", out if hidden else err.filename) from None
    return out


@contextmanager
def _signals_blocked():
    """SIGINT, SIGTERM and SIGHUP held (delivered after the block) meanwhile."""
    mask = hasattr(signal, "pthread_sigmask") and _SIGNALS
    if mask:
        signal.pthread_sigmask(signal.SIG_BLOCK, set(_SIGNALS))
    try:
        yield
    finally:
        if mask:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_SIGNALS))


def _load_renameat2():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


#: renameat2 of libc, or None (then the two-rename fallback is used)
_renameat2 = _load_renameat2()
_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


def exchange(a: Path, b: Path) -> bool:
    """Exchange the paths ``a`` and ``b`` atomically (Linux renameat2); False if the
    system or the filesystem cannot (then nothing changed); OSError otherwise."""
    if _renameat2 is None:
        return False
    rc = _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, getattr(errno, "ENOTSUP", -1)):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap(staging: Path, out: Path) -> None:
    """Put ``staging`` at ``out`` (which always exists throughout where the system can
    exchange two names); the earlier ``out`` is removed afterwards."""
    aside = None
    with _signals_blocked():
        if not os.path.lexists(out):
            os.rename(staging, out)
        elif exchange(staging, out):
            aside = staging
        else:
            aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rmdir(aside)
            _write_owner(staging, aside.name)
            os.rename(out, aside)
            try:
                os.rename(staging, out)
            except BaseException:
                os.rename(aside, out)
                raise
        try:                               # the record goes with the earlier directory
            if aside is None:
                os.unlink(out / OWNER)
            else:
                os.rename(out / OWNER, aside / OWNER)
        except OSError:
            pass
    try:
        _fsync(out.parent, directory=True)
    except OSError:
        pass                               # the swap is done; durability is best effort here
    if aside is not None:
        _remove_owned(aside)


@contextmanager
def staged_dir(out_dir, what: str = "--out"):
    """Yield a staging directory beside ``out_dir`` (checked by :func:`check_out_dir`); when
    the block succeeds, write its manifest and swap it into place (replacing an earlier
    directory there), else remove it.  An OSError while writing becomes IOFault (exit 74)
    naming the file; the earlier directory is then unchanged."""
    out = check_out_dir(out_dir, what)
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    except OSError as err:
        raise os_fault(err, f"{what} = {out_dir}", out.parent, always_io=True) from None
    try:
        try:
            _write_owner(staging, staging.name)
            yield staging
            write_manifest(staging)
            _fsync(staging, directory=True)
            os.chmod(staging, 0o755)
            _swap(staging, out)
        except OSError as err:
            if err.errno is None:
                raise
            path = _shown(err.filename, staging, out)
            raise IOFault(f"{what} = {out_dir}: cannot write {path}: {_describe(err)}; "
                          "nothing was replaced") from None
    except BaseException:
        if staging.exists():
            _remove_owned(staging)
        raise


# --------------------------------------------------------------------------- files
def header(kind: str, command: str) -> str:
    """wipcas's first line for a file of ``kind`` ("toml" or "md") written by ``command``."""
    return HEADERS[kind].format(command=command)


def carries_header(path: Path) -> bool:
    """True if the regular file ``path`` starts with one of wipcas's headers."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        first = os.read(fd, 512).split(b"\n", 1)[0].decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    finally:
        os.close(fd)
    return first.startswith(_MARKERS)


def check_out_file(path, what: str = "--out") -> Path:
    """Check, before the work, that the file ``path`` may be written: new, or a regular
    file that carries wipcas's header; never a directory, a symlink or a device.  Returns
    the absolute path; OutputError (exit 2) or IOFault (exit 74) otherwise."""
    p = _validate(path, what, "file")
    try:
        if os.path.islink(p):
            raise OutputError(f"{what} = {path}: is a symbolic link (to {os.readlink(p)}); "
                              "wipcas never replaces a symlink: name the file itself")
        if p.is_dir():
            raise OutputError(f"{what} = {path}: is a directory, expected a file")
        if os.path.lexists(p):
            if not p.is_file():
                raise OutputError(f"{what} = {path}: exists and is not a regular file")
            if not carries_header(p):
                raise OutputError(f"{what} = {path}: exists and was not written by wipcas (its "
                                  f"first line is not {_MARKERS[0].strip()!r}...): not "
                                  "overwritten; choose another name or remove it")
        _existing_ancestor(p, what, path)
    except OSError as err:
        raise os_fault(err, f"{what} = {path}", err.filename or p) from None
    return p


def write_text_atomic(path, text: str, kind: str, command: str, what: str = "--out") -> Path:
    """Write ``text`` headed by wipcas's first line (:func:`header`) to the file ``path``
    atomically (temporary file beside it, fsynced, then renamed), if :func:`check_out_file`
    allows it."""
    p = check_out_file(path, what)
    body = header(kind, command) + "\n" + text
    try:
        made = _makedirs(p.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.tmp-", dir=p.parent)
    except OSError as err:
        raise os_fault(err, f"{what} = {path}", err.filename or p.parent) from None
    try:
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(body)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
            check_out_file(path, what)        # nothing appeared meanwhile
            os.replace(tmp, p)
        except OSError as err:
            if err.errno is None:
                raise
            raise IOFault(f"{what} = {path}: cannot write {p}: {_describe(err)}; "
                          "nothing was replaced") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        _unmake(made)
        raise
    return p


def export_path(out, name: str) -> Path:
    """Where a single exported file goes: ``out`` itself if it names a ``.toml`` file (not
    an existing directory), else ``out/name``."""
    o = Path(out)
    if o.suffix.lower() == ".toml" and not o.is_dir():
        return o
    return o / name
