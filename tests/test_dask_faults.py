"""Issue 14, section 6: Dask faults end in bounded time with one line.

Bad or unsupported --scheduler addresses and non-Dask listeners (a silent socket, an HTTP
server, random bytes) are exit 2 within the stated 10 s connect timeout; a cluster with no
workers (no progress for --dask-timeout) and a scheduler killed mid-study are exit 69 with
the runs finished written as a study that says it is partial.  Loopback addresses only;
every subprocess under a hard timeout.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from wipcas.cli import exitcodes
from wipcas.cli.app import main

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parent.parent


def _config(tmp_path) -> Path:
    cfg = tmp_path / "study.toml"
    cfg.write_text((ROOT / "scenarios" / "robust.toml").read_text().replace("t_end = 20.0", "t_end = 2.0"))
    return cfg


def _mc(tmp_path, scheduler: str, *extra, timeout: float = 60):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "wipcas", "mc", "--config", str(_config(tmp_path)),
                        "--n", "8", "--out", str(tmp_path / "study"), "--quiet",
                        "--scheduler", scheduler, *extra], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout,
                       env={**os.environ, "WIPCAS_CACHE_DIR": os.environ.get(
                           "WIPCAS_CACHE_DIR", str(tmp_path.parent / "wipcas-cache"))})
    return r, time.monotonic() - t0


@pytest.mark.parametrize("address, words", [
    ("tls://127.0.0.1:8786", "tls:// needs TLS certificates"),
    ("ucx://127.0.0.1:8786", "ucx:// needs UCX"),
    ("inproc://x", "inproc:// is a scheduler inside one process"),
    ("tcp://", "must be a Dask scheduler address"),
])
def test_unsupported_scheduler_addresses_are_one_line_exit_2(address, words, tmp_path, capsys):
    rc = main(["mc", "--config", str(_config(tmp_path)), "--n", "2", "--out",
               str(tmp_path / "study"), "--scheduler", address])
    err = capsys.readouterr().err
    assert rc == exitcodes.USAGE, err
    assert err.strip().splitlines() == [err.strip()] and words in err and repr(address) in err
    assert not (tmp_path / "study").exists()


class _Listener:
    """A non-Dask TCP listener on 127.0.0.1: silent, HTTP, or random bytes."""

    def __init__(self, mode: str):
        self.mode, self.sock, self.conns = mode, socket.socket(), []
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            try:
                if self.mode == "http":
                    c.settimeout(2)
                    c.recv(65536)
                    c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                elif self.mode == "random":
                    c.sendall(os.urandom(1 << 16))
            except OSError:
                pass

    def close(self):
        self.stop.set()
        self.thread.join(5)
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["silent", "http", "random"])
def test_a_non_dask_listener_is_one_line_exit_2_within_the_connect_timeout(mode, tmp_path):
    srv = _Listener(mode)
    try:
        r, elapsed = _mc(tmp_path, f"tcp://127.0.0.1:{srv.port}")
    finally:
        srv.close()
    assert r.returncode == exitcodes.USAGE, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"--scheduler = tcp://127.0.0.1:{srv.port}: cannot connect to a Dask scheduler within 10 s" in lines[0]
    assert elapsed < 20, elapsed              # 10 s stated, plus wipcas's start-up
    assert not (tmp_path / "study").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scheduler(tmp_path):
    """A `dask scheduler` on 127.0.0.1 with no workers (a cluster whose workers all died)."""
    port = _free_port()
    log = open(tmp_path / "scheduler.log", "w+")
    proc = subprocess.Popen([str(Path(sys.executable).with_name("dask")), "scheduler", "--host",
                             "127.0.0.1", "--port", str(port), "--no-dashboard"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert proc.poll() is None, (tmp_path / "scheduler.log").read_text()
                time.sleep(0.2)
        yield proc, f"tcp://127.0.0.1:{port}", tmp_path / "scheduler.log"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        log.close()


def _assert_partial(tmp_path, r, words):
    assert r.returncode == exitcodes.UNAVAILABLE, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "lost its workers" in lines[0] and words in lines[0] and "partial study" in lines[0]
    summary = json.loads((tmp_path / "study" / "summary.json").read_text())
    assert summary["partial"] is True and summary["n_planned"] == 8
    assert summary["n_done"] + summary["n_missing"] == 8 and summary["n_missing"] > 0
    assert "PARTIAL STUDY" in summary["note"]
    rows = (tmp_path / "study" / "runs.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == summary["n_done"] == summary["n"]


@pytest.mark.slow
def test_no_workers_stops_after_dask_timeout_with_a_partial_study(scheduler, tmp_path):
    _, address, _ = scheduler
    r, elapsed = _mc(tmp_path, address, "--dask-timeout", "2")
    _assert_partial(tmp_path, r, "finished no chunk for --dask-timeout = 2 s")
    assert elapsed < 30


@pytest.mark.slow
def test_scheduler_killed_mid_study_is_one_line_exit_69(scheduler, tmp_path):
    proc, address, log = scheduler

    def kill_when_connected():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and "Receive client connection" not in log.read_text():
            time.sleep(0.1)
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)

    killer = threading.Thread(target=kill_when_connected, daemon=True)
    killer.start()
    r, elapsed = _mc(tmp_path, address, "--dask-timeout", "100")
    killer.join(5)
    _assert_partial(tmp_path, r, "connection to the scheduler was lost")
    assert elapsed < 60
