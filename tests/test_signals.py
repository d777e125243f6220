"""Issue 14, sections 3: signals and child processes.

SIGINT, SIGTERM and SIGHUP give one line and exit 130 / 143 / 129 (also while wipcas is
still loading); ``wipcas mc``'s local worker processes never outlive it (also when it is
killed with SIGKILL); a worker killed with SIGKILL (what the out-of-memory killer does)
has its chunks resubmitted, with results identical to an unfaulted run, and a second
death stops with one line, exit 69 and the runs finished kept as a partial study.
Every subprocess runs under a hard timeout and is checked by PID afterwards.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from wipcas.base import interrupt
from wipcas.cli import exitcodes
from wipcas.studies.backends import LocalBackend

ROOT = Path(__file__).resolve().parent.parent
WIPCAS = Path(sys.executable).with_name("wipcas")
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists() or os.name != "posix",
                                reason="needs /proc and POSIX signals")
CODE = {signal.SIGINT: exitcodes.INTERRUPTED, signal.SIGTERM: exitcodes.TERMINATED,
        signal.SIGHUP: exitcodes.HANGUP}
WORD = {signal.SIGINT: "interrupted (SIGINT)", signal.SIGTERM: "terminated (SIGTERM)",
        signal.SIGHUP: "hung up (SIGHUP)"}


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _kill_all(pids) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass


def _digest(d: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def _env(tmp_path) -> dict:
    env = dict(os.environ)
    env.setdefault("WIPCAS_CACHE_DIR", str(tmp_path.parent / "wipcas-cache"))
    return env


def _study_config(tmp_path, t_end: float) -> Path:
    cfg = tmp_path / "study.toml"
    cfg.write_text((ROOT / "scenarios" / "robust.toml").read_text()
                   .replace("t_end = 20.0", f"t_end = {t_end}"))
    return cfg


# --------------------------------------------------------------------------- while loading
@pytest.mark.slow
@pytest.mark.parametrize("cmd", ["module", "script"])
def test_a_signal_while_loading_is_one_line(cmd, tmp_path):
    """Signals from just after the interpreter started (it has used 0.1 s of CPU) to the
    first integration: always the signal's exit code with one line (or 0 had the run
    finished), never a traceback.  (On main: a KeyboardInterrupt traceback, or a silent
    SIGTERM.)"""
    argv = ([sys.executable, "-m", "wipcas"] if cmd == "module" else [str(WIPCAS)])
    argv += ["sim", "--config", str(ROOT / "scenarios" / "paper.toml"), "--out",
             str(tmp_path / "run"), "--format", "none"]
    cases = [(signal.SIGINT, d) for d in (0.0, 0.05, 0.1, 0.2, 0.4)]
    cases += [(signal.SIGTERM, 0.0), (signal.SIGTERM, 0.2), (signal.SIGHUP, 0.1)]
    for sig, delay in cases:
        proc = subprocess.Popen(argv, cwd=ROOT, env=_env(tmp_path), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            t0 = time.monotonic()   # past the interpreter's own start-up (site, the launcher)
            while proc.poll() is None and _cpu_seconds(proc.pid) < 0.1 and time.monotonic() - t0 < 10:
                time.sleep(0.005)
            time.sleep(delay)
            proc.send_signal(sig)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        where = f"{sig.name} at +{delay} s: rc {proc.returncode}, stderr {err!r}"
        assert "Traceback" not in err, where
        if proc.returncode == 0:            # it finished first
            continue
        assert proc.returncode == CODE[sig], where
        assert err.strip().splitlines() == [f"wipcas: {WORD[sig]}; earlier results are unchanged"], where
        assert not (tmp_path / "run").exists(), where


# --------------------------------------------------------------------------- mc workers
@pytest.fixture(scope="module")
def earlier_study(tmp_path_factory):
    """A small complete study written by wipcas (the earlier result that must survive)."""
    d = tmp_path_factory.mktemp("earlier")
    cfg = _study_config(d, 2.0)
    r = subprocess.run([sys.executable, "-m", "wipcas", "mc", "--config", str(cfg), "--n", "4",
                        "--workers", "1", "--out", str(d / "study"), "--quiet"], cwd=ROOT,
                       env=_env(d), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return d / "study"


def _start_mc(tmp_path, out: Path, n: int, t_end: float, workers: int = 2):
    cfg = _study_config(tmp_path, t_end)
    return subprocess.Popen([str(WIPCAS), "mc", "--config", str(cfg), "--n", str(n),
                             "--workers", str(workers), "--out", str(out), "--quiet"],
                            cwd=ROOT, env=_env(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_workers(proc, k: int = 2, timeout: float = 120.0) -> set[int]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()
        kids = {c for c in _children(proc.pid) if _alive(c)}
        if len(kids) >= k and all(_cpu_seconds(c) > 0.05 for c in kids):
            return kids
        time.sleep(0.02)
    raise AssertionError("the workers did not start")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT, signal.SIGKILL])
def test_signal_to_mc_leaves_no_worker_and_keeps_the_earlier_study(sig, earlier_study, tmp_path):
    import shutil
    out = tmp_path / "study"
    shutil.copytree(earlier_study, out)
    before = _digest(out)
    proc = _start_mc(tmp_path, out, n=400, t_end=20.0)
    kids = set()
    try:
        kids = _wait_for_workers(proc)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        t0 = time.monotonic()
        while any(_alive(k) for k in kids) and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        left = {k for k in kids if _alive(k)}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_all(kids)
    assert not left, f"{sig.name}: worker processes {left} outlived wipcas mc"
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == CODE[sig], err
        assert err.strip().splitlines() == [f"wipcas: {WORD[sig]}; earlier results are unchanged"]
    assert _digest(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study", "study.toml"]   # no staging left


N_KILL = 160


@pytest.mark.slow
def test_a_killed_worker_is_replaced_with_identical_results(tmp_path):
    """kill -9 of one worker mid-study: rc 0, runs.csv byte-identical to the unfaulted run."""
    faulted, clean = tmp_path / "faulted", tmp_path / "clean"
    # enough runs that the study outlasts the workers' start-up even with a warm compile cache
    # (24 runs finish in about 2 s, before a worker has been seen working)
    proc = _start_mc(tmp_path, faulted, n=N_KILL, t_end=10.0)
    kids = set()
    try:
        kids = _wait_for_workers(proc)
        victim = min(kids)
        os.kill(victim, signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_all(kids)
    assert proc.returncode == 0 and "Traceback" not in err, err
    proc = _start_mc(tmp_path, clean, n=N_KILL, t_end=10.0)
    out2, err2 = proc.communicate(timeout=300)
    assert proc.returncode == 0, err2
    assert (faulted / "runs.csv").read_bytes() == (clean / "runs.csv").read_bytes()
    summary = json.loads((faulted / "summary.json").read_text())
    assert summary["partial"] is False and summary["n"] == N_KILL


@pytest.mark.slow
def test_workers_that_keep_dying_give_a_partial_study_exit_69(tmp_path, earlier_study):
    """Every worker is killed as soon as it starts: one line, exit 69, and the runs finished
    (the first chunk runs in wipcas itself) written as a study that says it is partial.
    (``earlier_study`` has filled the compile cache: every child is killed here, and a
    killed compiler would add its own line.)"""
    out = tmp_path / "study"
    proc = _start_mc(tmp_path, out, n=24, t_end=10.0)
    seen = set()
    try:
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < 120:
            kids = _children(proc.pid) - seen
            _kill_all(kids)
            seen |= kids
            time.sleep(0.01)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_all(seen)
    assert proc.returncode == exitcodes.UNAVAILABLE, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "lost its workers" in lines[0] and "SIGKILL" in lines[0] and "partial" in lines[0], err
    summary = json.loads((out / "summary.json").read_text())
    rows = (out / "runs.csv").read_text().strip().splitlines()[1:]
    assert summary["partial"] is True and summary["n_planned"] == 24
    assert summary["n_done"] == summary["n"] == len(rows) >= 1
    assert summary["n_missing"] == 24 - len(rows) > 0
    assert "PARTIAL STUDY" in summary["note"]
    assert not any(_alive(k) for k in seen)


# --------------------------------------------------------------------------- LocalBackend
def _square_or_die(i: int, marker: str):
    if i == 3 and (marker == "always" or not os.path.exists(marker)):
        if marker != "always":
            Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return [i * i]


def test_local_backend_resubmits_once_then_gives_up(tmp_path):
    from wipcas.studies.backends import WorkersLost
    marker = str(tmp_path / "died-once")
    before = _children(os.getpid())      # other tests' long-lived helpers (resource tracker, ...)
    b = LocalBackend(2)
    assert b.map(_square_or_die, [(i, marker) for i in range(8)]) == [[i * i] for i in range(8)]
    assert os.path.exists(marker)
    with pytest.raises(WorkersLost, match="killed by SIGKILL .*twice") as lost:
        b.map(_square_or_die, [(i, "always") for i in range(8)])
    assert lost.value.results[3] is None and lost.value.results[0] == [0]
    assert all(r in (None, [i * i]) for i, r in enumerate(lost.value.results))
    assert not any(_alive(c) for c in _children(os.getpid()) - before)


class _Reaped:
    """A worker whose exit code another thread stores a moment after it was reaped."""

    def __init__(self, code: int, after_s: float):
        self.exitcode = None
        threading.Timer(after_s, setattr, (self, "exitcode", code)).start()


def test_a_worker_reaped_by_the_pools_thread_still_names_its_signal():
    # make test caught this: "a local worker process died" for a worker killed by SIGKILL,
    # whose status the pool's manager thread had taken but not yet stored
    from wipcas.studies import backends
    assert backends._death([_Reaped(-signal.SIGKILL, 0.05), _Reaped(-signal.SIGTERM, 0.1)]) \
        == "was killed by SIGKILL"
    assert backends._death([_Reaped(0, 0.0)]) == "died"


def _slow_square(i: int):
    time.sleep(0.2)
    return [i * i]


def test_meanwhile_runs_once_in_this_process_while_the_workers_compute():
    """``backend.meanwhile(job)``: job runs once, in this process, after the tasks went to
    the workers and before any result came back; the map's results are unchanged, an
    Exception from the job is swallowed, and without workers (LocalBackend(1)) it is not run."""
    b = LocalBackend(2)
    done, seen = [], []
    b.meanwhile(lambda: seen.append((os.getpid(), len(done))))
    tasks = [(i,) for i in range(6)]
    assert b.map(_slow_square, tasks, lambda i, r: done.append(i)) == [[i * i] for i in range(6)]
    assert seen == [(os.getpid(), 1)]        # only the first task (run here) had finished
    assert b.map(_slow_square, tasks) == [[i * i] for i in range(6)] and len(seen) == 1

    def boom():
        raise ValueError("not needed after all")
    b.meanwhile(boom)
    assert b.map(_slow_square, tasks) == [[i * i] for i in range(6)]
    one = LocalBackend(1)
    one.meanwhile(lambda: seen.append("no workers"))
    assert one.map(_slow_square, tasks[:2]) == [[0], [1]] and len(seen) == 1


def test_a_signal_during_the_meanwhile_job_ends_the_map():
    """A signal that arrives during the meanwhile job ends the map even when the job turned
    it into another exception (an import turns KeyboardInterrupt into ImportError): the
    Exception is not swallowed then, and no worker is left."""
    from wipcas.base.interrupt import Interrupted, guard
    before = _children(os.getpid())

    def interrupted_import():
        with guard():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(2)
            except KeyboardInterrupt:
                raise ImportError("import interrupted") from None
    b = LocalBackend(2)
    b.meanwhile(interrupted_import)
    with pytest.raises(Interrupted):
        b.map(_slow_square, [(i,) for i in range(6)])
    time.sleep(0.2)
    assert not any(_alive(c) for c in _children(os.getpid()) - before)


def test_the_meanwhile_job_runs_to_its_end_through_a_signal_then_the_map_ends():
    """A signal during the meanwhile job (an import: cut in half, it printed "Exception
    ignored in ... _get_module_lock" or aborted the interpreter at exit) does not stop the
    job; when the job ends, the map ends with Interrupted, and no worker is left."""
    from wipcas.base.interrupt import Interrupted
    before = _children(os.getpid())
    steps = []

    def import_like():
        os.kill(os.getpid(), signal.SIGTERM)
        for k in range(20):                 # the handler would raise at the next bytecode
            time.sleep(0.01)
            steps.append(k)
    b = LocalBackend(2)
    b.meanwhile(import_like)
    previous = interrupt.install()           # as the command line does
    try:
        with pytest.raises(Interrupted) as info:
            b.map(_slow_square, [(i,) for i in range(6)])
    finally:
        interrupt.restore(previous)
    assert steps == list(range(20)) and info.value.signum == signal.SIGTERM
    time.sleep(0.2)
    assert not any(_alive(c) for c in _children(os.getpid()) - before)


def test_a_child_forked_with_the_handlers_takes_the_default_action(tmp_path):
    """A process forked while wipcas's handlers are installed (a pool worker before its
    initializer resets them) dies of a SIGTERM as it would without a handler: killed by
    the signal, nothing on stderr (an Interrupted there printed "Process ForkProcess-N:" and
    a traceback from the worker's bootstrap when the pool ended it early).  The parent
    still gets Interrupted."""
    script = tmp_path / "fork.py"
    script.write_text(
        "import os, signal, sys, time\n"
        "from wipcas.base import interrupt\n"
        "interrupt.install()\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    try:\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        time.sleep(5)\n"
        "    finally:\n"
        "        os._exit(7)\n"
        "_, status = os.waitpid(pid, 0)\n"
        "print(os.WIFSIGNALED(status) and os.WTERMSIG(status))\n"
        "try:\n"
        "    with interrupt.guard():\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        time.sleep(5)\n"
        "except interrupt.Interrupted as e:\n"
        "    print('parent', e.name)\n")
    r = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(int(signal.SIGTERM)), "parent", "SIGTERM"], r.stdout
    assert r.stderr == "", r.stderr
