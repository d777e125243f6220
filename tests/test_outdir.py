"""Issue 14, sections 1, 2 and 7 (--out): nothing lost, nothing hung.

``--out`` replaces only what wipcas wrote (an empty directory, or one whose manifest
lists exactly its files; a file headed by wipcas's first line; never a symlink); the
swap leaves OUT in place or recoverable; stale staging directories of dead processes
are removed (and only those); operating-system errors are one line and exit 74 with
the earlier result intact.  Runs are tiny (test_cli_corpus.scenario_text: t_end = 0.05 s).
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from wipcas.cli import exitcodes
from wipcas.io.rundir import read_run

from test_cli_corpus import run_cli, scenario_text

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "scenarios"


def _digest(d: Path) -> dict:
    """{path relative to d: sha256} of every file under d (a docs tree has subdirectories)."""
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _one_line(err: str) -> None:
    assert "Traceback" not in err and "\n" not in err.strip(), err


@pytest.fixture(scope="module")
def cfg(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("cfg") / "ok.toml"
    p.write_text(scenario_text())
    return p


@pytest.fixture(scope="module")
def good_run(tmp_path_factory, cfg) -> Path:
    out = tmp_path_factory.mktemp("good") / "run"
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "none"])
    assert rc == 0, err
    return out


@pytest.fixture
def earlier(good_run, tmp_path) -> Path:
    """A copy of a complete run directory at tmp_path/out (the earlier result)."""
    d = tmp_path / "out"
    shutil.copytree(good_run, d)
    return d


@pytest.fixture
def no_sim(monkeypatch):
    """Fail the test if a simulation starts (the refusals come before the work)."""
    import wipcas.sim.run as cl
    monkeypatch.setattr(cl, "simulate", lambda sc: pytest.fail("simulated before checking --out"))


def _hidden(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


# --------------------------------------------------------------------------- 1. directories
DIR_COMMANDS = {
    "sim": lambda cfg: ["sim", "--config", str(cfg), "--format", "none"],
    "mc": lambda cfg: ["mc", "--config", str(cfg), "--n", "2", "--workers", "1", "--quiet"],
    "roa": lambda cfg: ["roa", "--config", str(cfg), "--theta", "0:0.1:2", "--theta-dot", "0:0:1",
                        "--workers", "1", "--quiet"],
    "compare": lambda cfg: ["compare", "--config", str(cfg), "--workers", "1", "--quiet"],
    "codegen": lambda cfg: ["codegen", "--config", str(SCEN / "paper.toml"), "--tau-max", "50"],
}


@pytest.mark.parametrize("command", sorted(DIR_COMMANDS))
def test_a_users_file_in_the_out_directory_survives(tmp_path, cfg, command, no_sim):
    n = tmp_path / "n"
    n.mkdir()
    (n / "thesis.md").write_text("three years of work\n")
    rc, _, err = run_cli([*DIR_COMMANDS[command](cfg), "--out", str(n)])
    assert rc == exitcodes.USAGE and "thesis.md" in err and "--out" in err, err
    _one_line(err)
    assert (n / "thesis.md").read_text() == "three years of work\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["n"]        # no staging left


@pytest.mark.parametrize("tree", ["docs", "scenarios/vehicles", "firmware"])
def test_directories_of_run_like_files_are_not_replaced(tmp_path, cfg, tree, no_sim):
    """What the old rule took for run directories: a docs tree of .md, a scenario tree of
    .toml, a user's firmware of .c/.h (for codegen)."""
    d = tmp_path / "d"
    if tree == "firmware":
        d.mkdir()
        (d / "main.c").write_text("int main(void) { return 0; }\n")
        (d / "board.h").write_text("#define LED 13\n")
        argv = DIR_COMMANDS["codegen"](cfg)
    else:
        shutil.copytree(ROOT / tree, d, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
        argv = DIR_COMMANDS["sim"](cfg)
    before = _digest(d)
    first = sorted(p.name for p in d.iterdir())[0]       # the first entry wipcas meets
    rc, _, err = run_cli([*argv, "--out", str(d)])
    assert rc == exitcodes.USAGE and repr(first) in err, err
    _one_line(err)
    assert _digest(d) == before


@pytest.mark.parametrize("change", ["edited", "extra", "missing", "subdir", "no_manifest"])
def test_a_run_directory_changed_after_wipcas_wrote_it_is_not_replaced(earlier, cfg, change, no_sim):
    named = {"edited": "metrics.json", "extra": "notes.txt", "missing": "claims.md",
             "subdir": "data", "no_manifest": "claims.md"}[change]
    if change == "edited":
        (earlier / "metrics.json").write_text((earlier / "metrics.json").read_text() + " ")
    elif change == "extra":
        (earlier / "notes.txt").write_text("my notes")
    elif change == "missing":
        (earlier / "claims.md").unlink()
    elif change == "subdir":
        (earlier / "data").mkdir()
    else:
        (earlier / "manifest.json").unlink()
    before = _digest(earlier) if change != "subdir" else None
    rc, _, err = run_cli([*DIR_COMMANDS["sim"](cfg), "--out", str(earlier)])
    assert rc == exitcodes.USAGE and repr(named) in err, err
    _one_line(err)
    if before is not None:
        assert _digest(earlier) == before


def test_an_empty_directory_and_an_unchanged_run_are_replaced(earlier, cfg, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    for d in (empty, earlier):
        rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(d), "--format", "none"])
        assert rc == 0, err
        read_run(d)
    assert _hidden(tmp_path) == []


def test_codegen_replaces_its_own_output(tmp_path):
    out = tmp_path / "fw"
    argv = ["codegen", "--config", str(SCEN / "paper.toml"), "--tau-max", "50", "--out", str(out)]
    rc, _, err = run_cli(argv)
    assert rc == 0, err
    assert (out / "manifest.json").is_file()
    first = _digest(out)
    rc, _, err = run_cli(argv)
    assert rc == 0, err
    assert _digest(out) == first                     # deterministic, and replaced in place
    (out / "main.c").write_text("int main(void) { return 0; }\n")
    rc, _, err = run_cli(argv)
    assert rc == exitcodes.USAGE and "'main.c'" in err, err
    assert (out / "main.c").is_file()


# --------------------------------------------------------------------------- 1. files, symlinks
def _file_argv(kind: str, good_run: Path) -> list[str]:
    if kind == "tune":
        return ["tune", "--config", str(SCEN / "vehicles" / "desktop.toml")]
    if kind == "claims":
        return ["claims", "--runs", str(good_run)]
    if kind == "scenarios":
        return ["scenarios", "--copy", "paper"]
    return ["mc", "--config", str(SCEN / "robust.toml"), "--export-run", "1"]


@pytest.mark.parametrize("kind", ["tune", "claims", "scenarios", "export"])
def test_files_not_written_by_wipcas_are_not_overwritten(tmp_path, good_run, kind, no_sim):
    target = tmp_path / ("mine.md" if kind == "claims" else "mine.toml")
    target.write_text("# my own notes\n")
    rc, _, err = run_cli([*_file_argv(kind, good_run), "--out", str(target)])
    assert rc == exitcodes.USAGE and str(target.name) in err and "not written by wipcas" in err, err
    _one_line(err)
    assert target.read_text() == "# my own notes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]


@pytest.mark.parametrize("kind", ["claims", "scenarios", "export"])
def test_files_wipcas_wrote_are_overwritten_and_stay_valid(tmp_path, good_run, kind):
    from wipcas.io.config import load_scenario
    target = tmp_path / ("c.md" if kind == "claims" else "s.toml")
    for _ in range(2):                               # the second run overwrites the first
        rc, _, err = run_cli([*_file_argv(kind, good_run), "--out", str(target)])
        assert rc == 0, err
    text = target.read_text()
    assert text.startswith("<!-- written by wipcas" if kind == "claims" else "# written by wipcas")
    if kind != "claims":
        load_scenario(target)                        # the header keeps the TOML valid
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]


@pytest.mark.parametrize("kind", ["sim", "codegen", "scenarios", "claims"])
@pytest.mark.parametrize("dangling", [False, True])
def test_a_symlink_is_never_replaced(tmp_path, cfg, good_run, kind, dangling, no_sim):
    target = tmp_path / "target"
    if not dangling:
        if kind in ("sim", "codegen"):
            shutil.copytree(good_run, target)        # a run directory: replaceable itself
        else:
            target.write_text("# written by wipcas tune; a file wipcas may overwrite\n")
    before = _digest(target) if target.is_dir() else (target.exists() and target.read_text())
    link = tmp_path / "link"
    link.symlink_to(target)
    argv = DIR_COMMANDS[kind](cfg) if kind in DIR_COMMANDS else _file_argv(kind, good_run)
    rc, _, err = run_cli([*argv, "--out", str(link)])
    assert rc == exitcodes.USAGE and "symbolic link" in err, err
    _one_line(err)
    assert link.is_symlink() and os.readlink(link) == str(target)
    after = _digest(target) if target.is_dir() else (target.exists() and target.read_text())
    assert after == before


def test_export_run_writes_the_named_file(tmp_path):
    from wipcas.io.config import load_scenario
    robust = str(SCEN / "robust.toml")
    rc, _, err = run_cli(["mc", "--config", robust, "--export-run", "2", "--out", str(tmp_path / "run.toml")])
    assert rc == 0, err
    assert (tmp_path / "run.toml").is_file()
    a = load_scenario(tmp_path / "run.toml")
    rc, _, err = run_cli(["mc", "--config", robust, "--export-run", "2", "--out", str(tmp_path / "dir")])
    assert rc == 0, err
    assert load_scenario(tmp_path / "dir" / "run_2.toml") == a     # the directory form still works


# --------------------------------------------------------------------------- 2. rename window
def _owner(pid: int) -> dict:
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        boot = None
    return {"pid": pid, "host": socket.gethostname(), "started": None, "boot": boot}


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait(timeout=60)
    return p.pid


def test_a_run_hidden_by_a_killed_swap_is_restored_by_a_reader(earlier, tmp_path):
    before = _digest(earlier)
    hidden = tmp_path / ".out.old-k1ll3d"
    os.rename(earlier, hidden)                       # SIGKILL between the two renames
    rc, _, err = run_cli(["claims", "--runs", str(earlier), "--out", str(tmp_path / "c.md")])
    assert rc == 0, err
    assert _digest(earlier) == before and not hidden.exists()


def test_a_run_hidden_by_a_killed_swap_is_restored_by_the_next_run(earlier, tmp_path, cfg, no_sim):
    before = _digest(earlier)
    hidden = tmp_path / ".out.old-k1ll3d"
    os.rename(earlier, hidden)
    from wipcas.io.rundir import check_out_dir
    check_out_dir(earlier)                           # the next run's check, before its work
    assert _digest(earlier) == before and not hidden.exists()


def test_a_damaged_hidden_run_is_not_restored(earlier, tmp_path):
    hidden = tmp_path / ".out.old-k1ll3d"
    os.rename(earlier, hidden)
    (hidden / "metrics.json").write_text("{}")
    rc, _, err = run_cli(["claims", "--runs", str(earlier), "--out", str(tmp_path / "c.md")])
    assert rc == exitcodes.USAGE, err
    assert hidden.is_dir() and not earlier.exists()


@pytest.mark.parametrize("path", ["exchange", "fallback"])
def test_a_failing_second_rename_keeps_out(earlier, tmp_path, cfg, monkeypatch, path):
    """EACCES on the rename that puts the new run in place: OUT is still the earlier run."""
    import wipcas.io.outdir as outdir
    if path == "fallback":
        monkeypatch.setattr(outdir, "_renameat2", None)
    else:
        monkeypatch.setattr(outdir, "_renameat2", lambda *a: (_ for _ in ()).throw(
            PermissionError(errno.EACCES, "Permission denied", str(earlier))))
    real = os.rename

    def rename(src, dst):
        if Path(src).name.startswith(".out.tmp-"):
            raise PermissionError(errno.EACCES, "Permission denied", str(src))
        return real(src, dst)
    monkeypatch.setattr(os, "rename", rename)
    before = _digest(earlier)
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(earlier), "--format", "none"])
    assert rc == exitcodes.IO_ERROR and "Permission denied" in err and str(earlier) in err, err
    _one_line(err)
    assert _digest(earlier) == before and _hidden(tmp_path) == []


def test_the_swap_replaces_without_a_moment_without_out(earlier, tmp_path, cfg, monkeypatch):
    """With rename-exchange the earlier OUT is never renamed away (os.rename(OUT, ...) is
    not called), and a fallback swap also ends with the new run and nothing hidden."""
    import wipcas.io.outdir as outdir
    if outdir._renameat2 is None:
        pytest.skip("no renameat2 on this system")
    real = os.rename

    def rename(src, dst):
        assert Path(src) != earlier, "OUT renamed away: a window without OUT"
        return real(src, dst)
    monkeypatch.setattr(os, "rename", rename)
    cfg2 = tmp_path / "second.toml"
    cfg2.write_text(scenario_text(name="second"))
    rc, _, err = run_cli(["sim", "--config", str(cfg2), "--out", str(earlier), "--format", "none"])
    assert rc == 0, err
    assert read_run(earlier)[1]["scenario"] == "second" and _hidden(tmp_path) == []


_KILLER = textwrap.dedent("""
    import os, signal, sys
    import wipcas.io.rundir as outputs
    where = sys.argv[1]
    if where == "writing":
        real = outputs.write_csv
        def write_csv(columns, path):
            real(columns, path)
            os.kill(os.getpid(), signal.SIGKILL)
        outputs.write_csv = write_csv
    else:                                   # between the two renames of the fallback
        import wipcas.io.outdir as outdir
        outdir._renameat2 = None
        real = os.rename
        def rename(src, dst):
            real(src, dst)
            if ".old-" in os.path.basename(dst):
                os.kill(os.getpid(), signal.SIGKILL)
        os.rename = rename
    from wipcas.cli.app import main
    sys.exit(main(sys.argv[2:]))
""")


@pytest.mark.slow
@pytest.mark.parametrize("where", ["writing", "between_renames"])
def test_sigkill_leftovers_are_cleaned_or_restored(earlier, tmp_path, cfg, where):
    before = _digest(earlier)
    cfg2 = tmp_path / "second.toml"
    cfg2.write_text(scenario_text(name="second"))
    r = subprocess.run([sys.executable, "-c", _KILLER, where, "sim", "--config", str(cfg2),
                        "--out", str(earlier), "--format", "none"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == -signal.SIGKILL, r.stderr
    assert any(n.startswith(".out.tmp-") for n in _hidden(tmp_path)), _hidden(tmp_path)
    if where == "between_renames":
        assert not earlier.exists()                  # the window the issue describes
        read_run(earlier)                            # a reader restores it
    assert _digest(earlier) == before
    rc, _, err = run_cli(["sim", "--config", str(cfg2), "--out", str(earlier), "--format", "none"])
    assert rc == 0, err
    assert read_run(earlier)[1]["scenario"] == "second"
    assert _hidden(tmp_path) == [], _hidden(tmp_path)   # the dead run's staging is gone


def test_stale_staging_of_a_dead_process_is_removed_and_a_live_ones_kept(earlier, tmp_path, cfg):
    dead, live, unknown = (tmp_path / f".out.tmp-{s}" for s in ("dead", "live", "unknown"))
    for d, pid in ((dead, _dead_pid()), (live, os.getpid()), (unknown, None)):
        d.mkdir()
        (d / "trajectory.csv").write_text("t\n0\n")
        if pid is not None:
            (d / ".wipcas-staging").write_text(json.dumps({**_owner(pid), "aside": d.name}))
    other_host = tmp_path / ".out.tmp-elsewhere"
    other_host.mkdir()
    (other_host / ".wipcas-staging").write_text(json.dumps(
        {**_owner(_dead_pid()), "host": "another-host.example", "aside": other_host.name}))
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(earlier), "--format", "none"])
    assert rc == 0, err
    assert not dead.exists()
    assert live.is_dir() and unknown.is_dir() and other_host.is_dir()


def test_a_kill_after_the_exchange_is_cleaned(earlier, tmp_path, cfg, good_run):
    """Killed after the exchange, before the owner record moved on: OUT holds the new run
    and the record; the earlier run sits in the staging name.  The next run removes both."""
    aside = tmp_path / ".out.tmp-ex"
    shutil.copytree(good_run, aside)
    (earlier / ".wipcas-staging").write_text(json.dumps({**_owner(_dead_pid()), "aside": aside.name}))
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(earlier), "--format", "none"])
    assert rc == 0, err
    assert not aside.exists() and not (earlier / ".wipcas-staging").exists()
    read_run(earlier)


# --------------------------------------------------------------------------- 7. OS errors
def _check_fault(rc, err, earlier, before, tmp_path, words):
    assert rc == exitcodes.IO_ERROR, err
    _one_line(err)
    assert words in err and str(earlier) in err, err
    assert _digest(earlier) == before
    assert _hidden(tmp_path) == [], _hidden(tmp_path)


@pytest.mark.parametrize("code, words", [(errno.ENOSPC, "No space left on device"),
                                         (errno.EFBIG, "File too large")])
def test_a_write_error_is_one_line_and_exit_74(earlier, tmp_path, cfg, monkeypatch, code, words):
    import wipcas.io.rundir as outputs

    def fail(columns, path):
        Path(path).write_text("t,x\n0,")
        raise OSError(code, os.strerror(code), str(path))
    monkeypatch.setattr(outputs, "write_csv", fail)
    before = _digest(earlier)
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(earlier), "--format", "none"])
    _check_fault(rc, err, earlier, before, tmp_path, words)
    assert str(earlier / "trajectory.csv") in err


def test_fsync_eio_is_exit_74(earlier, tmp_path, cfg, monkeypatch):
    def eio(fd):
        raise OSError(errno.EIO, "Input/output error")
    monkeypatch.setattr(os, "fsync", eio)
    before = _digest(earlier)
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(earlier), "--format", "none"])
    _check_fault(rc, err, earlier, before, tmp_path, "Input/output error")


def test_fsync_eio_on_a_file_output_keeps_the_earlier_file(tmp_path, monkeypatch):
    target = tmp_path / "s.toml"
    assert run_cli(["scenarios", "--copy", "paper", "--out", str(target)])[0] == 0
    before = target.read_bytes()
    monkeypatch.setattr(os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(errno.EIO, "Input/output error")))
    rc, _, err = run_cli(["scenarios", "--copy", "line_rk", "--out", str(target)])
    assert rc == exitcodes.IO_ERROR and "Input/output error" in err and str(target) in err, err
    _one_line(err)
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


_FSIZE = textwrap.dedent("""
    import resource, sys
    import wipcas.io.rundir as outputs
    real = outputs.write_run
    def write_run(*a, **k):       # the limit from here on: the compile cache is not tested here
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))
        return real(*a, **k)
    outputs.write_run = write_run
    from wipcas.cli.app import main
    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.slow
def test_file_size_limit_efbig_in_a_subprocess(earlier, tmp_path, cfg):
    """`ulimit -f 2` (RLIMIT_FSIZE, 2 KiB) while the run directory is written: Python
    ignores SIGXFSZ, the write gets EFBIG."""
    before = _digest(earlier)
    r = subprocess.run([sys.executable, "-c", _FSIZE, "sim", "--config", str(cfg), "--out",
                        str(earlier), "--format", "none"], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    _check_fault(r.returncode, r.stderr, earlier, before, tmp_path, "File too large")
    assert str(earlier / "trajectory.csv") in r.stderr


@pytest.mark.parametrize("shape", ["component_256", "path_4200"])
@pytest.mark.parametrize("kind", ["sim", "scenarios"])
def test_names_too_long_are_exit_74(tmp_path, cfg, shape, kind, no_sim):
    out = (tmp_path / ("a" * 256) if shape == "component_256"
           else tmp_path.joinpath(*["b" * 200] * 21))
    assert len(str(out)) > (256 if shape == "component_256" else 4200)
    argv = (["sim", "--config", str(cfg), "--format", "none"] if kind == "sim"
            else ["scenarios", "--copy", "paper"])
    rc, _, err = run_cli([*argv, "--out", str(out)])
    assert rc == exitcodes.IO_ERROR and "File name too long" in err and str(out) in err, err
    _one_line(err)
    assert sorted(tmp_path.iterdir()) == [], "directories left behind"


@pytest.fixture
def tiny_fs(tmp_path):
    """A 64 KiB tmpfs (root only; skipped where it cannot be mounted)."""
    mnt = tmp_path / "fs"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root to mount a tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                       capture_output=True, timeout=30)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr!r}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def test_disk_full_on_a_real_small_filesystem(tiny_fs, cfg, good_run):
    out = tiny_fs / "out"
    shutil.copytree(good_run, out)
    before = _digest(out)
    with open(tiny_fs / "filler", "wb", buffering=0) as fh:   # fill the rest of the disk
        try:
            while True:
                fh.write(b"\0" * 4096)
        except OSError as err:
            assert err.errno == errno.ENOSPC
    rc, _, err = run_cli(["sim", "--config", str(cfg), "--out", str(out), "--format", "none"])
    assert rc == exitcodes.IO_ERROR and "No space left on device" in err and str(out) in err, err
    _one_line(err)
    assert _digest(out) == before
    assert _hidden(tiny_fs) == []
