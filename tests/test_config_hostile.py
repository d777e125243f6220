"""Issue 14 section 9: scenario files and the API under hostile input.

* nesting: 100,000 nested arrays, 50,000 nested inline tables or a 100,000-part dotted key
  (each about 200 kB, under the 1 MB file limit) are refused before parsing with one line
  naming the file, the depth and the limit (exit 2), not a RecursionError traceback or
  minutes of parsing and gigabytes of memory;
* only a regular file is read (or /dev/stdin as a pipe, which keeps working): a FIFO, a
  character device, a socket or a directory is refused at once (exit 2), never waited on;
* an integer beyond the floating-point range (10**400) is a ValueError naming the field
  in every validating constructor, not an OverflowError.

Every CLI run is a subprocess with a hard timeout and an address-space limit, and is
checked to be gone afterwards; the user's scenario file is checked to be unchanged.
"""
from __future__ import annotations

import math
import os
import resource
import socket
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from wipcas.io.config import MAX_NESTING, load_scenario, nesting_depth
from wipcas.control.controllers import Controller, Gains
from wipcas.control.lqr import LqrGains
from wipcas.studies.spec import MonteCarloSpec
from wipcas.model.params import Params
from wipcas.control.planner import PlannerGains
from wipcas.sim.scenario import Initial, Noise, Push, SimOptions

ROOT = Path(__file__).resolve().parents[1]
SMALL = (ROOT / "scenarios" / "paper.toml").read_text().replace("t_end = 20.0", "t_end = 0.05")
assert "t_end = 0.05" in SMALL
HUGE = 10**400


def _limit_memory():                       # a blow-up fails the run instead of the machine
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


def wipcas(*args, stdin=None, input_bytes=None, timeout=60, cwd=None):
    """Run `python -m wipcas ARGS`; (returncode, stdout, stderr).  Killed after ``timeout``
    (a hang fails the test), and checked to have exited (no process left behind)."""
    env = {**os.environ, "WIPCAS_CACHE_DIR": os.environ.get("WIPCAS_CACHE_DIR", "")}
    env = {k: v for k, v in env.items() if v}
    p = subprocess.Popen([sys.executable, "-m", "wipcas", *args], stdin=stdin if stdin is not None
                         else (subprocess.PIPE if input_bytes is not None else subprocess.DEVNULL),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd, env=env,
                         preexec_fn=_limit_memory)
    try:
        out, err = p.communicate(input_bytes, timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail(f"wipcas {' '.join(args)}: still running after {timeout} s (hang)")
    assert p.poll() is not None
    with pytest.raises(ProcessLookupError):   # the process is gone (reaped), not left behind
        os.kill(p.pid, 0)
    return p.returncode, out.decode(), err.decode()


def _assert_refused(rc, out, err, *words, out_dir=None):
    assert "Traceback" not in out + err, err[-3000:]
    assert rc == 2, (rc, err[-3000:])
    msg = err.strip()
    assert "\n" not in msg and msg.startswith("wipcas: error: "), msg
    for w in words:
        assert w in msg, (w, msg)
    if out_dir is not None:
        assert not out_dir.exists()


# --------------------------------------------------------------------------- nesting
DEEP = {
    "arrays_100k": ("x = " + "[" * 100_000 + "]" * 100_000, "100,000 deep"),
    "inline_tables_50k": ("x = " + "{ a = " * 50_000 + "1" + " }" * 50_000, "50,000 deep"),
    "dotted_key_100k": (".".join(["a"] * 100_000) + " = 1", "100,000 dotted parts"),
    "dotted_header_100k": ("[" + ".".join(["a"] * 100_000) + "]", "100,000 dotted parts"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(DEEP))
def test_deep_nesting_is_refused_before_parsing(tmp_path, case):
    body, words = DEEP[case]
    cfg = tmp_path / "deep.toml"
    text = SMALL + "\n[noise]\n" + body + "\n" if case.startswith(("arrays", "inline")) else SMALL + "\n" + body + "\n"
    cfg.write_text(text)
    assert len(text.encode()) < 1_000_000
    rc, out, err = wipcas("sim", "--config", str(cfg), "--out", str(tmp_path / "run"), timeout=60)
    _assert_refused(rc, out, err, str(cfg), words, f"at most {MAX_NESTING}", out_dir=tmp_path / "run")
    assert cfg.read_text() == text            # the user's file is untouched


def test_nesting_scanner_ignores_strings_and_comments(tmp_path):
    """Brackets inside strings and comments are not nesting: such a file loads, and the
    scenario is the one without them."""
    many = "[" * 100 + "{" * 100
    text = SMALL.replace('name = "paper_corrected"', f"name = \"p{'[' * 50}\"  # {many}")
    text += f"\n# {many}\n[noise]\ntheta = 0.001  # {many}\n"
    assert text != SMALL and nesting_depth(text)[0] == 1
    cfg = tmp_path / "strings.toml"
    cfg.write_text(text)
    sc = load_scenario(cfg)
    assert sc.name == "p" + "[" * 50 and sc.noise.theta == 0.001
    # the limit itself: MAX_NESTING levels are fine for the scanner, one more is not
    assert nesting_depth("x = " + "[" * MAX_NESTING + "]" * MAX_NESTING)[0] == MAX_NESTING
    assert nesting_depth("x = " + "[" * (MAX_NESTING + 1))[1:] == (1, 1)


# --------------------------------------------------------------------------- non-regular files
@pytest.mark.slow
def test_fifo_is_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "f.toml"
    os.mkfifo(fifo)
    rc, out, err = wipcas("sim", "--config", str(fifo), "--out", str(tmp_path / "run"), timeout=30)
    _assert_refused(rc, out, err, str(fifo), "named pipe", "regular file", out_dir=tmp_path / "run")
    link = tmp_path / "link.toml"             # a symlink to it: the same
    link.symlink_to(fifo)
    rc, out, err = wipcas("sim", "--config", str(link), "--out", str(tmp_path / "run"), timeout=30)
    _assert_refused(rc, out, err, str(link), "named pipe", out_dir=tmp_path / "run")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["dev_zero", "dev_null", "directory", "socket"])
def test_devices_sockets_and_directories_are_refused(tmp_path, kind):
    sock = None
    if kind == "socket":
        path = tmp_path / "s.toml"
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
    else:
        path = Path({"dev_zero": "/dev/zero", "dev_null": "/dev/null", "directory": str(tmp_path)}[kind])
    try:
        rc, out, err = wipcas("sim", "--config", str(path), "--out", str(tmp_path / "run"), timeout=30)
    finally:
        if sock is not None:
            sock.close()
    word = {"dev_zero": "character device", "dev_null": "character device",
            "directory": "is a directory", "socket": "a socket"}[kind]
    _assert_refused(rc, out, err, str(path), word, out_dir=tmp_path / "run")


@pytest.mark.slow
def test_stdin_pipe_still_works_and_gives_the_files_result(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    rc, out, err = wipcas("sim", "--config", str(cfg), "--out", str(tmp_path / "a"), "--format", "none",
                          timeout=300)
    assert rc == 0, err[-3000:]
    rc, out, err = wipcas("sim", "--config", "/dev/stdin", "--out", str(tmp_path / "b"), "--format", "none",
                          input_bytes=SMALL.encode(), timeout=300)
    assert rc == 0, err[-3000:]
    for name in ("trajectory.csv", "scenario.toml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    # stdin that is a terminal-like device (here /dev/null) is refused, not read
    with open(os.devnull, "rb") as devnull:
        rc, out, err = wipcas("sim", "--config", "/dev/stdin", "--out", str(tmp_path / "c"),
                              stdin=devnull, timeout=30)
    _assert_refused(rc, out, err, "/dev/stdin", "character device", out_dir=tmp_path / "c")


# --------------------------------------------------------------------------- huge integers
def _numeric_fields(cls, base: dict):
    return [f.name for f in fields(cls) if isinstance(base[f.name], (int, float))
            and not isinstance(base[f.name], bool)]


@pytest.mark.parametrize("value", [HUGE, -HUGE, 10**5000], ids=["1e400", "-1e400", "1e5000"])
def test_every_numeric_field_refuses_an_integer_beyond_float_range(value):
    """Params, Gains and LqrGains, field by field: ValueError naming the field (the same
    kind of error as nan), never OverflowError or an unprintable-integer error."""
    cases = []
    for cls, base, where in ((Params, Params.paper().as_dict(), "Params."),
                             (Gains, Gains.paper().as_dict(), "controller."),
                             (LqrGains, LqrGains.defaults().as_dict(), "controller.")):
        names = _numeric_fields(cls, base)
        assert len(names) == len(fields(cls))
        cases += [(cls, base, k, where + k) for k in names]
    assert len(cases) == 10 + 17 + 8
    for cls, base, k, label in cases:
        with pytest.raises(ValueError) as err:
            cls(**{**base, k: value})
        msg = str(err.value)
        assert msg.startswith(label + " "), (label, msg)
        assert len(msg) < 300 and "Exceeds the limit" not in msg, msg
        with pytest.raises(ValueError):      # nan gets the same kind of error
            cls(**{**base, k: math.nan})


@pytest.mark.parametrize("value", [HUGE, -HUGE], ids=["1e400", "-1e400"])
def test_other_validating_constructors_refuse_it_too(value):
    checks = {
        "PlannerGains.lambda1": lambda: PlannerGains(value, 1.0, 1.0),
        "noise.theta": lambda: Noise(theta=value),
        "noise.rate_hz": lambda: Noise(rate_hz=value),
        "sim.t_end": lambda: SimOptions(t_end=value),
        "initial.x_e": lambda: Initial(x_e=value),
        "push.t": lambda: Push(t=value, theta_dot=0.1),
        "push.theta_dot": lambda: Push(t=0.1, theta_dot=value),
        "montecarlo.vary.m_p": lambda: MonteCarloSpec(vary=(("m_p", value),)),
        "montecarlo.initial.x_e": lambda: MonteCarloSpec(initial=(("x_e", (0.0, value)),)),
        "montecarlo.torque_limit": lambda: MonteCarloSpec(torque_limit=value),
        "controller.torque_limit": lambda: Controller.build("corrected", Params.paper(),
                                                            torque_limit=value),
    }
    for label, make in checks.items():
        with pytest.raises(ValueError) as err:
            make()
        assert str(err.value).startswith(label + " "), (label, str(err.value))
    # math.inf stays "no limit"
    assert Controller.build("corrected", Params.paper(), torque_limit=math.inf).torque_limit == math.inf
