"""Shared pytest setup.

``make check-generated`` (test_generated.py: ``python -m derive --check generated``, then
``python -m wipcas.cgen --check generated``) regenerates everything and takes ~30 s.  When that test is selected, the subprocess is started as soon as
collection finishes so that it runs while the other tests do; the test then only
waits for it (fixture ``derive_check``).  Nothing happens when the test is not selected
or with ``--collect-only``.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHECK_TEST = "test_generated_is_byte_identical_to_a_fresh_regeneration"
CHECK_CMD = ["/bin/sh", "-c", f'"{sys.executable}" -m derive --check generated && '
             f'"{sys.executable}" -m wipcas.cgen --check generated']
_STATE: dict = {}


def _start_check():
    out = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(CHECK_CMD, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, text=True)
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
            proc.kill()
            proc.wait()
        out.close()


@pytest.fixture
def derive_check():
    """(returncode, output) of the two checks of ``make check-generated``."""
    if "check" not in _STATE:
        _start_check()
    proc, out = _STATE["check"]
    proc.wait(timeout=900)
    out.seek(0)
    return proc.returncode, out.read()
