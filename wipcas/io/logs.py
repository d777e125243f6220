"""Logs of a run, for ``wipcas identify``: read, validate, write (issue 19).

Format (CSV, UTF-8)::

    # comment lines start with '#', anywhere; blank lines are ignored
    t,tau_l,tau_r,theta,theta_dot,v,omega
    0.00,0.12,0.11,0.0501,0.002,0.0,0.0
    ...

* a header row of column names, then one row per sample, all values numbers;
* required: ``t`` (s, strictly increasing) and the input: either ``tau_l``, ``tau_r`` (N*m:
  the wheel torques applied over [t_k, t_k+1), in the vehicle's actuation) or ``duty_l``,
  ``duty_r`` (the motor drivers' duty cycles in [-1, 1], held over [t_k, t_k+1); the
  torque then comes from the motor model of ``[identify.motors]``), optionally with
  ``v_bat`` (V, the battery voltage at each sample; else the motors' V_bat);
* measured columns, any of: the states by their names ``x, y, phi, theta, v, omega,
  theta_dot`` (SI units: m, rad, m/s, rad/s); the raw IMU ``gyro_x, gyro_y, gyro_z`` (rad/s)
  and ``accel_x, accel_y, accel_z`` (m/s^2, specific force: +g on z at rest upright), body
  frame (``docs/sensors.md``); the raw encoders ``enc_l, enc_r`` (cumulative integer counts
  of each wheel relative to its motor's stator).  A *measured-state* log (states only, tau
  input) must include ``theta`` and one of ``v`` / ``theta_dot``; a *raw* log (any raw
  column or duty input) must include one of theta, accel_x, accel_z (the tilt) and one of
  v, theta_dot, gyro_y, enc_l, enc_r.

Every problem is one :class:`LogError` line (exit 2) naming the file, the column and the
row (1-based data row, and the file's line): a missing or unknown column, a value that is
not a finite number, a non-increasing ``t``, a tilt beyond pi/2 or a rate beyond
:data:`MAX_RATE` (degrees?), a duty beyond 1 (percent?), an encoder count that is not an
integer, a file larger than :data:`MAX_LOG_BYTES` (refused by its size, before it is read).
"""
from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np

from wipcas.analysis.identify import (ENCODER_COLUMNS, IMU_COLUMNS, RATE_ONE_OF, REQUIRED_ONE_OF,
                                      TILT_ONE_OF, Log)
from wipcas.base.errors import UsageError
from wipcas.model.exported import STATE_NAMES

#: largest log file accepted, bytes (checked before reading)
MAX_LOG_BYTES = 200_000_000
#: fewest samples a log must have
MIN_ROWS = 20
#: |theta_dot|, |omega| above this (rad/s) are taken for degrees per second
MAX_RATE = 50.0
#: |gyro_*| above this (rad/s) are taken for degrees per second
MAX_GYRO = 50.0
#: |accel_*| above this (m/s^2) are taken for the wrong unit (mg? 10 g is far beyond a
#: balancing vehicle)
MAX_ACCEL = 100.0
REQUIRED = ("t", "tau_l", "tau_r")
TORQUE_COLUMNS = ("tau_l", "tau_r")
DUTY_COLUMNS = ("duty_l", "duty_r", "v_bat")
SENSOR_COLUMNS = IMU_COLUMNS + ENCODER_COLUMNS + DUTY_COLUMNS
LOG_COLUMNS = ("t",) + TORQUE_COLUMNS + DUTY_COLUMNS + STATE_NAMES + IMU_COLUMNS + ENCODER_COLUMNS


class LogError(UsageError):
    """A log that cannot be used: one line naming the file, the column and the row."""


def _open_checked(path: Path) -> bytes:
    try:
        st = os.stat(path)
    except OSError as err:
        raise LogError(f"--log {path}: cannot read: {err.strerror or err}") from None
    except ValueError as err:
        raise LogError(f"--log {path!r}: not a usable path: {err}") from None
    if not stat.S_ISREG(st.st_mode):
        raise LogError(f"--log {path}: is not a regular file (a log must be a CSV file)")
    if st.st_size > MAX_LOG_BYTES:
        raise LogError(f"--log {path}: {st.st_size:,} bytes; a log may have at most "
                       f"{MAX_LOG_BYTES:,} bytes (split it into several --log files)")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_LOG_BYTES + 1)
    except OSError as err:
        raise LogError(f"--log {path}: cannot read: {err.strerror or err}") from None
    if len(raw) > MAX_LOG_BYTES:
        raise LogError(f"--log {path}: more than {MAX_LOG_BYTES:,} bytes; a log may have at most "
                       f"{MAX_LOG_BYTES:,} bytes")
    return raw


def read_log(path) -> Log:
    """Read and validate the log at ``path`` (module docstring); LogError on any problem."""
    path = Path(path)
    raw = _open_checked(path)
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise LogError(f"--log {path}: line {line}: not UTF-8 text (byte 0x{raw[err.start]:02x})") from None
    header, rows = None, []          # rows: (line number, fields)
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in s.split(",")]
        if header is None:
            header = (n, fields)
        else:
            rows.append((n, fields))
    if header is None:
        raise LogError(f"--log {path}: no header row (expected e.g. t,tau_l,tau_r,theta,theta_dot)")
    names = header[1]
    _check_header(path, header[0], names)
    if len(rows) < MIN_ROWS:
        raise LogError(f"--log {path}: {len(rows)} data rows; a log needs at least {MIN_ROWS}")
    data = np.empty((len(rows), len(names)))
    for i, (n, fields) in enumerate(rows):
        if len(fields) != len(names):
            raise LogError(f"--log {path}: row {i + 1} (line {n}): {len(fields)} values, the "
                           f"header has {len(names)} columns {names}")
        for j, f in enumerate(fields):
            try:
                v = float(f)
            except ValueError:
                raise LogError(f"--log {path}: column {names[j]}, row {i + 1} (line {n}): "
                               f"{f!r} is not a number") from None
            if not math.isfinite(v):
                raise LogError(f"--log {path}: column {names[j]}, row {i + 1} (line {n}): "
                               f"{f!r}: must be a finite number (NaN and inf are not allowed)")
            data[i, j] = v
    col = {name: data[:, j] for j, name in enumerate(names)}
    lines = [n for n, _ in rows]
    _check_values(path, col, lines)
    _check_raw(path, col, lines)
    measured = {k: col[k] for k in STATE_NAMES + IMU_COLUMNS + ENCODER_COLUMNS if k in col}
    if "tau_l" in col:
        return Log(col["t"], np.column_stack([col["tau_l"], col["tau_r"]]), measured, str(path))
    return Log(col["t"], None, measured, str(path),
               duty=np.column_stack([col["duty_l"], col["duty_r"]]), v_bat=col.get("v_bat"))


def _check_header(path, line: int, names: list) -> None:
    seen = set()
    for name in names:
        if name in seen:
            raise LogError(f"--log {path}: line {line}: column {name!r} appears twice in the header")
        seen.add(name)
        if name not in LOG_COLUMNS:
            raise LogError(f"--log {path}: line {line}: unknown column {name!r}; allowed columns "
                           f"are {list(LOG_COLUMNS)}")
    if "t" not in seen:
        raise LogError(f"--log {path}: column 't' is missing (required: t, the inputs tau_l, tau_r "
                       "or duty_l, duty_r, and measured columns)")
    tau, duty = seen & set(TORQUE_COLUMNS), seen & {"duty_l", "duty_r"}
    if tau and duty:
        raise LogError(f"--log {path}: columns {sorted(tau | duty)}: give either the torques "
                       "tau_l, tau_r or the duty cycles duty_l, duty_r, not both")
    for pair in (TORQUE_COLUMNS, ("duty_l", "duty_r")):
        if seen & set(pair) and not set(pair) <= seen:
            miss = next(c for c in pair if c not in seen)
            raise LogError(f"--log {path}: column {miss!r} is missing (the input is "
                           f"{pair[0]}, {pair[1]})")
    if not tau and not duty:
        raise LogError(f"--log {path}: column 'tau_l' is missing (required: the wheel torques "
                       "tau_l, tau_r, or the duty cycles duty_l, duty_r)")
    if "v_bat" in seen and not duty:
        raise LogError(f"--log {path}: column 'v_bat': the battery voltage is used with duty_l, "
                       "duty_r only (torque inputs need none)")
    raw = bool(duty) or bool(seen & set(IMU_COLUMNS + ENCODER_COLUMNS))
    if not raw:
        if "theta" not in seen:
            raise LogError(f"--log {path}: column 'theta' is missing (required: t, tau_l, tau_r, "
                           "theta and at least one of v, theta_dot)")
        if not any(k in seen for k in REQUIRED_ONE_OF):
            raise LogError(f"--log {path}: columns v and theta_dot are both missing; a log needs "
                           "at least one of them")
    else:
        if not seen & set(TILT_ONE_OF):
            raise LogError(f"--log {path}: no tilt column: a log with raw sensor columns needs one "
                           f"of {list(TILT_ONE_OF)}")
        if not seen & set(RATE_ONE_OF):
            raise LogError(f"--log {path}: no rate column: a log with raw sensor columns needs one "
                           f"of {list(RATE_ONE_OF)}")


def _check_values(path, col: dict, lines: list) -> None:
    t = col["t"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise LogError(f"--log {path}: column t, row {i + 1} (line {lines[i]}): t = {t[i]!r} is "
                       f"not greater than the previous t = {t[i - 1]!r}; t must increase strictly")
    th = col.get("theta", np.zeros(0))
    bad = np.flatnonzero(np.abs(th) >= math.pi / 2)
    if bad.size:
        i = int(bad[0])
        raise LogError(f"--log {path}: column theta, row {i + 1} (line {lines[i]}): theta = "
                       f"{th[i]!r}: |theta| >= pi/2 rad (the vehicle has fallen); degrees? theta "
                       "must be in radians, and a log must end before a fall")
    for name in ("theta_dot", "omega"):
        if name in col:
            bad = np.flatnonzero(np.abs(col[name]) > MAX_RATE)
            if bad.size:
                i = int(bad[0])
                raise LogError(f"--log {path}: column {name}, row {i + 1} (line {lines[i]}): "
                               f"{name} = {col[name][i]!r}: |{name}| > {MAX_RATE:g} rad/s is not "
                               "plausible for a balancing vehicle; degrees per second? rates must "
                               "be in rad/s")


def _check_raw(path, col: dict, lines: list) -> None:
    """Units and kinds of the raw sensor columns."""
    checks = [(c, MAX_GYRO, "rad/s; degrees per second? gyro rates must be in rad/s")
              for c in IMU_COLUMNS[:3]]
    checks += [(c, MAX_ACCEL, "m/s^2; milli-g or counts? the specific force must be in m/s^2")
               for c in IMU_COLUMNS[3:]]
    checks += [(c, 1.0, "the duty cycle is a fraction in [-1, 1]; percent?")
               for c in ("duty_l", "duty_r")]
    for name, limit, why in checks:
        if name in col:
            bad = np.flatnonzero(np.abs(col[name]) > limit)
            if bad.size:
                i = int(bad[0])
                raise LogError(f"--log {path}: column {name}, row {i + 1} (line {lines[i]}): "
                               f"{name} = {col[name][i]!r}: |{name}| > {limit:g} {why}")
    for name in ENCODER_COLUMNS:
        if name in col:
            bad = np.flatnonzero(col[name] != np.round(col[name]))
            if bad.size:
                i = int(bad[0])
                raise LogError(f"--log {path}: column {name}, row {i + 1} (line {lines[i]}): "
                               f"{name} = {col[name][i]!r}: encoder columns are cumulative "
                               "integer counts (not angles or rates)")
    if "v_bat" in col:
        bad = np.flatnonzero(~((col["v_bat"] > 0) & (col["v_bat"] < 1000)))
        if bad.size:
            i = int(bad[0])
            raise LogError(f"--log {path}: column v_bat, row {i + 1} (line {lines[i]}): v_bat = "
                           f"{col['v_bat'][i]!r}: the battery voltage must be in (0, 1000) V")


def log_text(columns: dict, comments=()) -> str:
    """CSV text of a log: ``# comment`` lines, the header, the rows (repr of each float)."""
    names = [n for n in LOG_COLUMNS if n in columns]
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    out = [f"# {c}" for c in comments] + [",".join(names)]
    ints = [n in ENCODER_COLUMNS for n in names]
    out += [",".join(str(int(v)) if i else repr(float(v)) for v, i in zip(row, ints))
            for row in data]
    return "\n".join(out) + "\n"
