"""The command line's error boundary (wipcas.cli.app.main): only UsageError and its
subclasses (ConfigError, OutputError, RunDirError, BackendError) are exit 2; any other
exception is a bug in wipcas: exit 70 and one line, with the traceback only when
WIPCAS_DEBUG=1."""
from __future__ import annotations

import contextlib
import io

import pytest

from wipcas.base.errors import ConfigError, OutputError, RunDirError, UsageError
from wipcas.cli import exitcodes
from wipcas.cli.app import main
from wipcas.cli.commands import scenarios
from wipcas.io import config


def _run(argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def test_config_error_is_a_usage_error_and_a_value_error():
    assert config.ConfigError is ConfigError
    for cls in (ConfigError, OutputError, RunDirError):
        assert issubclass(cls, UsageError) and issubclass(cls, ValueError)


def _inject(monkeypatch, exc):
    def broken(args):
        raise exc
    monkeypatch.setattr(scenarios, "run", broken)


@pytest.mark.parametrize("exc", [ValueError("deep inside: bad shape (3,)"), KeyError("theta"),
                                 TypeError("unsupported operand"), RuntimeError("oops"),
                                 ZeroDivisionError("float division by zero"),
                                 OSError("not wrapped in IOFault")])
def test_injected_bug_is_exit_70_one_line(monkeypatch, exc):
    monkeypatch.delenv("WIPCAS_DEBUG", raising=False)
    _inject(monkeypatch, exc)
    rc, out, err = _run(["scenarios"])
    assert rc == exitcodes.INTERNAL == 70
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    name = type(exc).__name__
    assert lines[0].startswith(f"wipcas: internal error: {name}: "), lines[0]
    assert lines[0].endswith("(this is a bug in wipcas; please report it with the command line)")
    assert "Traceback" not in err
    # the message itself is in the line (KeyError's str() is the repr of its key)
    assert str(exc).split()[0] in lines[0]


def test_debug_env_prints_the_traceback(monkeypatch):
    monkeypatch.setenv("WIPCAS_DEBUG", "1")
    _inject(monkeypatch, ValueError("deep inside"))
    rc, _, err = _run(["scenarios"])
    assert rc == 70
    assert "Traceback (most recent call last)" in err and "in broken" in err
    assert err.strip().splitlines()[-1].startswith("wipcas: internal error: ValueError: deep inside")


@pytest.mark.parametrize("exc", [UsageError("--copy = 'x': not a shipped scenario"),
                                 ConfigError("a.toml: [sim].t_end = -1: must be a finite number > 0"),
                                 OutputError("out: cannot write")])
def test_usage_errors_stay_exit_2(monkeypatch, exc):
    _inject(monkeypatch, exc)
    rc, _, err = _run(["scenarios"])
    assert rc == exitcodes.USAGE == 2
    assert err == f"wipcas: error: {exc}\n"


def test_bad_input_still_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\npreset = "paper"\nm_p = 1e400\n[trajectory]\nkind = "circle"\n'
                   "radius = 2.0\nomega = 0.5\n", encoding="utf-8")
    rc, _, err = _run(["sim", "--config", str(bad), "--out", str(tmp_path / "o")])
    assert rc == 2, err
    assert str(bad) in err and "[vehicle].m_p" in err
    rc, _, err = _run(["scenarios", "--copy", "no_such_scenario", "--out", str(tmp_path / "c.toml")])
    assert rc == 2 and "--copy" in err


def test_internal_is_in_the_help():
    assert "70   internal error" in exitcodes.HELP
