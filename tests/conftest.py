"""Shared pytest setup.

``make check-generated`` (test_generated.py: ``python -m derive --check generated``, then
``python -m wipcas.cgen --check generated``) regenerates everything and takes about 5 minutes of one core.  When that test is selected, the
subprocess is started as soon as
collection finishes so that it runs while the other tests do; the test then only
waits for it (fixture ``derive_check``).  Nothing happens when the test is not selected
or with ``--collect-only``.  Under pytest-xdist only worker gw0 starts it, and hands the
result to whichever worker runs the test through a directory named by the run's id.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHECK_TEST = "test_generated_is_byte_identical_to_a_fresh_regeneration"
CHECK_CMD = ["/bin/sh", "-c", f'"{sys.executable}" -m derive --check generated && '
             f'"{sys.executable}" -m wipcas.cgen --check generated']
_STATE: dict = {}


def _handoff() -> Path | None:
    """Under pytest-xdist (``make test`` runs ``-n 2``), the directory through which the
    worker that starts the check (gw0) hands its result to the worker that runs the test;
    None in a plain run."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None or os.environ.get("PYTEST_XDIST_WORKER") is None:
        return None
    return Path(tempfile.gettempdir()) / f"wipcas-derive-check-{run}"


def _start_check():
    hand = _handoff()
    if hand is None:
        out = tempfile.TemporaryFile(mode="w+")
        proc = subprocess.Popen(CHECK_CMD, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
                                text=True)
        _STATE["check"] = (proc, out)
        return
    if os.environ["PYTEST_XDIST_WORKER"] != "gw0":
        return                                    # gw0 starts it; the others wait for the file
    hand.mkdir(exist_ok=True)
    out = open(hand / "output", "w")
    # the exit status is written last, then renamed into place: its presence means "done"
    cmd = ["/bin/sh", "-c", f'{CHECK_CMD[2]}; echo $? > "{hand}/rc.tmp" && '
           f'mv "{hand}/rc.tmp" "{hand}/rc"']
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, text=True)
    _STATE["check"] = (proc, out)


def pytest_collection_finish(session):
    if session.config.option.collectonly:
        return
    if any(item.name == CHECK_TEST for item in session.items):
        _start_check()


def pytest_sessionfinish(session, exitstatus):
    started = _STATE.pop("check", None)
    if started is not None:
        proc, out = started
        if proc.poll() is None:  # only the process this conftest started
            if _handoff() is not None and exitstatus in (0, 1):
                # another worker may still be waiting for it: let it finish
                try:
                    proc.wait(timeout=900)
                except subprocess.TimeoutExpired:
                    pass
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        out.close()


@pytest.fixture
def derive_check():
    """(returncode, output) of the two checks of ``make check-generated``."""
    hand = _handoff()
    if hand is not None:
        deadline = time.monotonic() + 900
        while not (hand / "rc").exists():
            if time.monotonic() > deadline:
                pytest.fail(f"the regeneration check started by worker gw0 did not finish "
                            f"in 900 s ({hand})")
            time.sleep(0.5)
        rc = int((hand / "rc").read_text().strip() or "1")
        output = (hand / "output").read_text()
        shutil.rmtree(hand, ignore_errors=True)
        return rc, output
    if "check" not in _STATE:
        _start_check()
    proc, out = _STATE["check"]
    proc.wait(timeout=900)
    out.seek(0)
    return proc.returncode, out.read()


#: the firmware's own compile flags (docs/guide/firmware.md): warnings are errors
KIT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
              "-Wdouble-promotion", "-Wfloat-conversion")


@pytest.fixture
def compile_kit(tmp_path):
    """compile_kit(kit, single) -> the compiler's CompletedProcess: the kit's files written
    into tmp_path and its .c files built as one shared library with KIT_CFLAGS."""
    import subprocess

    def build(kit, single: int):
        for name, text in kit.files:
            (tmp_path / name).write_text(text)
        srcs = [str(tmp_path / n) for n, _ in kit.files if n.endswith(".c")]
        return subprocess.run(["gcc", *KIT_CFLAGS, f"-DWIP_SINGLE={single}", "-fPIC", "-shared",
                               "-I", str(tmp_path), *srcs, "-o", str(tmp_path / "lib.so"),
                               "-lm"], capture_output=True, text=True, timeout=300)
    return build
