"""Issue 14, sections 4 and 7 (the compile cache): damaged entries, a garbling or hanging
compiler, and operating-system errors on ``$WIPCAS_CACHE_DIR``.  A cache fault never fails
a run: one line on stderr, then the entry is rebuilt or CasADi's virtual machine is used.

Entries are built by a child process so that this process never has the damaged library
mapped (truncating a library a process has mapped faults *that* process; the check runs
before ``dlopen``).  Every subprocess runs under a hard timeout."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from wipcas.sim import compiler

ROOT = Path(__file__).resolve().parent.parent
PROBE = "h14_faults_probe"


def _env(cache: Path, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WIPCAS_")}
    env.update({"WIPCAS_CACHE_DIR": str(cache), **extra})
    return env


def _probe(k: float) -> ca.Function:
    x = ca.SX.sym("x")
    return ca.Function(PROBE, [x], [k * x + 1])


_BUILD = textwrap.dedent(f"""
    import sys, casadi as ca
    from wipcas import compiler
    x = ca.SX.sym("x")
    lib = compiler.compiled([ca.Function("{PROBE}", [x], [float(sys.argv[1]) * x + 1])], "probe")
    print("VM" if lib is None else float(lib["{PROBE}"](2.0)))
""")


def _child_build(cache: Path, k: float, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _BUILD, repr(k)], cwd=ROOT, env=_env(cache, **env),
                          capture_output=True, text=True, timeout=120)


def _entry(cache: Path) -> Path:
    libs = sorted(cache.glob("probe_*.so"))
    assert len(libs) == 1, libs
    return libs[0]


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """This process's compiler state, reset (and restored afterwards), on a fresh cache."""
    cache = tmp_path / "cache"
    monkeypatch.setenv(compiler.ENV_CACHE, str(cache))
    monkeypatch.delenv(compiler.ENV_CC, raising=False)
    monkeypatch.delenv(compiler.ENV_CC_TIMEOUT, raising=False)
    monkeypatch.setattr(compiler, "_warned", False)
    monkeypatch.setattr(compiler, "_loaded", {})
    return cache


def _wipcas_lines(err: str) -> list[str]:
    assert "Traceback" not in err, err
    return [ln for ln in err.splitlines() if ln.startswith("wipcas:")]


# --------------------------------------------------------------------------- damaged entries
def _foreign_library(tmp_path: Path) -> bytes:
    """A valid shared library that is not the entry (it lacks the entry's functions)."""
    src = tmp_path / "foreign.c"
    src.write_text("int foreign(void) { return 42; }\n")
    so = tmp_path / "foreign.so"
    subprocess.run([compiler.compiler(), "-shared", "-fPIC", str(src), "-o", str(so)], check=True,
                   timeout=60)
    return so.read_bytes()


DAMAGE = ["truncated", "zero_bytes", "random", "foreign", "no_sidecar", "sidecar_mismatch"]


@pytest.mark.slow
@pytest.mark.skipif(compiler.compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("damage", DAMAGE)
def test_a_damaged_entry_is_removed_and_rebuilt_with_one_line(fresh, tmp_path, capsys, damage):
    k = 3.0 + DAMAGE.index(damage)                   # one key per case: never loaded here before
    r = _child_build(fresh, k)
    assert r.returncode == 0 and r.stdout.strip() == str(2 * k + 1), r.stderr
    lib = _entry(fresh)
    good = lib.read_bytes()
    if damage == "truncated":
        os.truncate(lib, 4096)
    elif damage == "zero_bytes":
        lib.write_bytes(b"")
    elif damage == "random":
        lib.write_bytes(np.random.default_rng(14).bytes(len(good)))
    elif damage == "foreign":
        lib.write_bytes(_foreign_library(tmp_path))
    elif damage == "no_sidecar":
        compiler.sidecar(lib).unlink()
    else:
        meta = json.loads(compiler.sidecar(lib).read_text())
        meta["sha256"] = hashlib.sha256(b"another library").hexdigest()
        compiler.sidecar(lib).write_text(json.dumps(meta))
    capsys.readouterr()
    out = compiler.compiled([_probe(k)], "probe")
    assert out is not None and float(out[PROBE](2.0)) == 2 * k + 1
    lines = _wipcas_lines(capsys.readouterr().err)
    assert len(lines) == 1 and str(lib) in lines[0] and "rebuilding" in lines[0], lines
    # the rebuilt entry verifies, and the next process uses it silently
    assert compiler.check_entry(lib, lib.stem.rsplit("_", 1)[1]) is None
    r = _child_build(fresh, k)
    assert r.returncode == 0 and r.stdout.strip() == str(2 * k + 1), r.stderr
    assert _wipcas_lines(r.stderr) == []


@pytest.mark.skipif(compiler.compiler() is None, reason="needs a C compiler")
def test_an_entry_replaced_after_loading_is_not_served_stale(fresh, capsys):
    """``_loaded`` serves a library only while its file is the one that was loaded."""
    f = _probe(11.0)
    assert float(compiler.compiled([f], "probe")[PROBE](2.0)) == 23.0
    lib = _entry(fresh)
    bad = lib.with_name("bad.tmp")
    bad.write_bytes(lib.read_bytes()[:4096])
    os.replace(bad, lib)       # another process damages the entry (this mapping stays valid)
    capsys.readouterr()
    out = compiler.compiled([f], "probe")
    assert float(out[PROBE](2.0)) == 23.0
    lines = _wipcas_lines(capsys.readouterr().err)
    assert len(lines) == 1 and str(lib) in lines[0], lines
    assert lib.stat().st_size > 4096 and compiler.check_entry(lib, lib.stem.rsplit("_", 1)[1]) is None


# --------------------------------------------------------------------------- bad compilers
def _script(path: Path, body: str) -> str:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return str(path)


def test_a_compiler_writing_garbage_never_enters_the_cache(fresh, tmp_path, capsys, monkeypatch):
    cc = _script(tmp_path / "garbage-cc", 'for a; do [ "$prev" = -o ] && head -c 5000 /dev/urandom '
                 '> "$a"; prev=$a; done\nexit 0\n')
    monkeypatch.setenv(compiler.ENV_CC, cc)
    assert compiler.compiled([_probe(21.0)], "probe") is None           # the VM is used
    lines = _wipcas_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "does not load" in lines[0] and "virtual machine" in lines[0], lines
    assert list(fresh.glob("*.so")) == [] and list(fresh.glob("*.sha256")) == []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_hanging_compiler_is_stopped_at_the_timeout(tmp_path):
    pids = tmp_path / "pids"
    cc = _script(tmp_path / "hang-cc", f'echo $$ >> "{pids}"\nsleep 300 &\necho $! >> "{pids}"\nwait\n')
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-c", _BUILD, "31.0"], cwd=ROOT,
                            env=_env(tmp_path / "cache", WIPCAS_CC=cc, WIPCAS_CC_TIMEOUT="1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("wipcas hung on a compiler that never returns")
    finally:
        for pid in (int(p) for p in pids.read_text().split()) if pids.exists() else ():
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 0 and out.strip() == "VM", err
    assert time.monotonic() - t0 < 30
    lines = _wipcas_lines(err)
    assert len(lines) == 1 and "did not finish within 1 s" in lines[0], lines
    # the compiler and its child are gone (killed with their process group, not orphaned)
    deadline = time.monotonic() + 5
    left = [int(p) for p in pids.read_text().split()]
    while any(_alive(p) for p in left) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in left), left


# --------------------------------------------------------------------------- cache dir OS errors
_SIM = textwrap.dedent("""
    import hashlib, sys
    import numpy as np
    from wipcas import Scenario, simulate
    from wipcas.sim.scenario import SimOptions
    # rk named: its compiled run equals the VM bit for bit (dopri5's twin agrees to 1e-10, not
    # bit for bit), and its C source (the rk library: 274 kB) fits the 512 KiB file-size limit
    # of the "file_too_large" case while what cc1 writes (1.5 MB of assembly) does not
    r = simulate(Scenario.paper("corrected", sim=SimOptions(t_end=0.5, integrator="rk")))
    print(r.message, hashlib.sha256(np.ascontiguousarray(r.states).tobytes()).hexdigest())
""")


def _sim_child(cache: str, prefix: list[str] | None = None, limit_fsize: int | None = None, **env):
    def limit():
        import resource
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_fsize, limit_fsize))
    return subprocess.run([*(prefix or []), sys.executable, "-c", _SIM], cwd=ROOT,
                          env=_env(Path(cache), **env), capture_output=True, text=True, timeout=300,
                          preexec_fn=limit if limit_fsize else None)


@pytest.fixture(scope="module")
def vm_digest(tmp_path_factory):
    """The paper scenario (0.5 s) on CasADi's VM: what a run with a faulty cache must give."""
    r = _sim_child(str(tmp_path_factory.mktemp("vm")), WIPCAS_CC="none")
    assert r.returncode == 0, r.stderr
    return r.stdout


def _can_mount() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=8k tmpfs /mnt"],
                       capture_output=True, timeout=30)
    return r.returncode == 0


def _in_tmpfs(mnt: Path, opts: str) -> list[str]:
    """Run the child in a private mount namespace with a small tmpfs on ``mnt`` (it vanishes
    with the child: nothing to unmount)."""
    return ["unshare", "-m", "sh", "-c", f'mount -t tmpfs -o {opts} tmpfs "{mnt}" && exec "$@"', "sh"]


CASES = {
    "component_256_bytes": ("x" * 256, "File name too long"),
    "path_4200_bytes": ("/".join(["y" * 99] * 42), "File name too long"),
    "not_a_directory": ("file/sub", "Not a directory"),
    "read_only": ("ro/cache", "Read-only file system"),
    "disk_full": ("full/cache", "No space left on device"),
    "file_too_large": ("big/cache", "File size limit exceeded"),
}


@pytest.mark.slow
@pytest.mark.skipif(compiler.compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("case", list(CASES))
def test_an_os_error_on_the_cache_dir_is_one_line_and_the_run_continues(tmp_path, vm_digest, case):
    rel, words = CASES[case]
    cache = tmp_path / rel
    prefix, fsize = None, None
    if case == "not_a_directory":
        (tmp_path / "file").write_text("a file, not a directory\n")
    elif case in ("read_only", "disk_full"):
        if not _can_mount():
            pytest.skip("needs root and unshare to mount a tmpfs")
        mnt = cache.parent
        mnt.mkdir()
        prefix = _in_tmpfs(mnt, "ro,size=64k" if case == "read_only" else "size=8k")
    elif case == "file_too_large":
        fsize = 512 * 1024              # > the C source, < what cc1 writes
    r = _sim_child(str(cache), prefix, fsize)
    assert r.returncode == 0, r.stderr
    assert r.stdout == vm_digest                    # the VM's numbers, bit for bit
    lines = _wipcas_lines(r.stderr)
    assert len(lines) == 1, r.stderr
    assert str(cache.parent if case == "disk_full" else cache)[:4000] in lines[0]
    assert words in lines[0] and "virtual machine" in lines[0], lines


# --------------------------------------------------------------------------- the CLI, end to end
@pytest.mark.slow
@pytest.mark.skipif(compiler.compiler() is None, reason="needs a C compiler")
def test_sim_on_a_truncated_cache_rebuilds_and_gives_the_same_run(tmp_path):
    """Issue 14 section 4 as reported: ``truncate -s 4096 C/*.so`` made the next ``wipcas sim``
    die of a bus error (exit 135)."""
    cfg = tmp_path / "paper.toml"
    cfg.write_text((ROOT / "scenarios" / "paper.toml").read_text().replace(
        "t_end = 20.0", "t_end = 2.0", 1))
    cache = tmp_path / "cache"

    def sim(out):
        return subprocess.run([sys.executable, "-m", "wipcas", "sim", "--config", str(cfg), "--out",
                               str(tmp_path / out), "--format", "none"], cwd=ROOT, env=_env(cache),
                              capture_output=True, text=True, timeout=300)
    r1 = sim("r1")
    assert r1.returncode == 0, r1.stderr
    libs = sorted(cache.glob("*.so"))
    assert libs
    for lib in libs:
        os.truncate(lib, 4096)
    r2 = sim("r2")
    assert r2.returncode == 0, (r2.returncode, r2.stderr)
    lines = _wipcas_lines(r2.stderr)
    assert len(lines) == len(libs) and all("rebuilding" in ln for ln in lines), lines
    for name in ("trajectory.csv",):
        assert (tmp_path / "r1" / name).read_bytes() == (tmp_path / "r2" / name).read_bytes()
    r3 = sim("r3")
    assert r3.returncode == 0 and _wipcas_lines(r3.stderr) == [], r3.stderr
