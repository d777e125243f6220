"""The ``sequence`` trajectory (issue 20, B11): unicycle-consistent everywhere, continuous at
the joins, runtime keys (one compiled loop for any sequence), TOML round trip, bad segments as
one-line errors, and the shipped scenario tracked by the corrected controller."""
from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from wipcas.base.errors import ConfigError
from wipcas.control import sequence as seq
from wipcas.control.trajectory import make_trajectory, trajectory_function
from wipcas.io.config import load_scenario, scenario_from_dict, scenario_to_toml

ROOT = Path(__file__).resolve().parent.parent
SEGS = [{"kind": "line", "length": 2.0, "speed": 0.5},
        {"kind": "arc", "radius": 1.0, "angle": math.pi / 2, "speed": 0.5},
        {"kind": "turn", "angle": -math.pi / 2, "rate": 1.0},
        {"kind": "line", "length": 1.0, "speed": 0.4},
        {"kind": "stop", "duration": 2.0}]


def _traj(segs=SEGS, blend=0.5, heading=0.3):
    return make_trajectory("sequence", blend=blend, heading=heading, segments=segs)


def _joins(tr):
    T = np.cumsum([s.nominal()[2] for s in tr.segments])[:-1]
    return T


def test_unicycle_constraint_by_finite_differences_including_joins():
    tr = _traj()
    joins = _joins(tr)
    b = tr.keys["blend"]
    t = np.concatenate([np.linspace(0.0, tr.duration() + 2.0, 3001),
                        *[j + np.linspace(-b / 2 - 0.05, b / 2 + 0.05, 41) for j in joins]])
    h = 1e-5
    r, rp, rm = tr.evaluate(t), tr.evaluate(t + h), tr.evaluate(t - h)
    d = {k: (rp[k] - rm[k]) / (2 * h) for k in r}
    np.testing.assert_allclose(d["x_d"], r["v_d"] * np.cos(r["phi_d"]), atol=1e-7)
    np.testing.assert_allclose(d["y_d"], r["v_d"] * np.sin(r["phi_d"]), atol=1e-7)
    np.testing.assert_allclose(d["phi_d"], r["omega_d"], atol=1e-7)
    np.testing.assert_allclose(d["v_d"], r["v_d_dot"], atol=1e-6)
    np.testing.assert_allclose(d["omega_d"], r["omega_d_dot"], atol=1e-6)


def test_continuous_at_every_piece_boundary():
    tr = _traj()
    k = tr.param_vector()
    starts = k[2:].reshape(seq.N_PIECES, len(seq.PIECE_FIELDS))[:, 0]
    starts = starts[(starts > 0) & (starts < seq.PAD_T0)]
    eps = 1e-9
    lo, hi = tr.evaluate(starts - eps), tr.evaluate(starts + eps)
    for name in ("x_d", "y_d", "phi_d", "v_d", "omega_d"):
        np.testing.assert_allclose(lo[name], hi[name], atol=1e-7, err_msg=name)


def test_blends_keep_distance_and_heading_change_and_bound_acceleration():
    tr = _traj(heading=0.0)
    t = np.linspace(0.0, tr.duration() + 1.0, 40001)
    r = tr.evaluate(t)
    # heading change: +pi/2 (arc) - pi/2 (turn) = 0; distance: 2 + pi/2 + 1 m
    assert abs(r["phi_d"][-1]) < 1e-12
    dist = np.trapezoid(r["v_d"], t)
    assert dist == pytest.approx(2.0 + math.pi / 2 + 1.0, abs=1e-6)
    # the speed never steps: |v_d'| <= 15/8 |dv| / blend, here dv <= 0.5
    assert np.max(np.abs(r["v_d_dot"])) <= 15 / 8 * 0.5 / 0.5 + 1e-9
    # far from the joins the path is the unblended one: the middle of the first line
    mid = tr.evaluate([1.5])
    assert mid["x_d"][0] == pytest.approx(0.75) and mid["y_d"][0] == pytest.approx(0.0)
    x, y, phi = tr.end_pose()
    assert (x, y, phi) == pytest.approx((r["x_d"][-1], r["y_d"][-1], r["phi_d"][-1]))
    assert abs(x - 4.0) < 0.05 and abs(y - 1.0) < 0.05      # nominal corner path ends at (4, 1)


def test_keys_are_runtime_inputs_of_fixed_size():
    f = trajectory_function("sequence")
    a, b = _traj(), _traj(SEGS[:2], blend=0.2, heading=-1.0)
    assert a.param_vector().size == b.param_vector().size == f.size1_in(1)
    for tr in (a, b):      # the kind's function with k as input is the trajectory itself
        t = np.linspace(0, 8, 17)
        want = tr.evaluate(t)
        got = np.asarray(f.map(t.size)(t.reshape(1, -1), np.tile(tr.param_vector(), (t.size, 1)).T))
        np.testing.assert_allclose(got[0], want["x_d"], atol=1e-12)


def test_any_sequence_shares_one_closed_loop_structure():
    """The compile cache is keyed by the structure: another sequence (other segments, other
    count) has the same structure and P layout, only P's values differ; pickling keeps it."""
    import pickle
    from wipcas.sim.closedloop import layout, pack, structure_of
    a = load_scenario(ROOT / "scenarios" / "sequence.toml")
    b = dataclasses.replace(a, trajectory=_traj(SEGS[:3], blend=0.3, heading=1.0))
    assert structure_of(a) == structure_of(b)
    assert pack(a).shape == pack(b).shape == (layout(structure_of(a)).size,)
    assert not np.array_equal(pack(a), pack(b))
    assert pickle.loads(pickle.dumps(b.trajectory)) == b.trajectory


@pytest.mark.parametrize("segs, blend, match", [
    ([{"kind": "line", "length": -1.0, "speed": 0.5}], 0.1,
     r"^trajectory\.segments\[0\]\.length = -1\.0: must be a finite number > 0"),
    ([SEGS[0], {"kind": "line", "length": 1.0, "speed": 0.0}], 0.1,
     r"^trajectory\.segments\[1\]\.speed = 0\.0: must be a finite number > 0"),
    ([SEGS[0], SEGS[0], {"kind": "arc", "radius": -1, "angle": 1.0, "speed": 1.0}], 0.1,
     r"^trajectory\.segments\[2\]\.radius = -1: must be a finite number > 0"),
    ([{"kind": "spiral"}], 0.1, r"^trajectory\.segments\[0\]\.kind = 'spiral': unknown"),
    ([SEGS[0]] * 17, 0.1, r"^trajectory\.segments = '17 segments': must have 1 to 16"),
    ([{"kind": "turn", "angle": 1.0}], 0.1, r"segments\[0\]\.rate = \(missing\): required"),
    ([{"kind": "stop", "duration": 1.0, "speed": 2.0}], 0.1, r"segments\[0\]\.speed = 2\.0: not a field"),
    ([{"kind": "stop", "duration": 0.2}], 0.5, r"segments\[0\] = .*lasts 0\.2 s, shorter than blend"),
])
def test_bad_segments_are_one_line_errors(segs, blend, match):
    with pytest.raises(ValueError, match=match) as err:
        _traj(segs, blend=blend)
    assert "\n" not in str(err.value)


def test_config_error_names_the_field(tmp_path):
    d = tomllib.loads((ROOT / "scenarios" / "sequence.toml").read_text())
    d["trajectory"]["segments"][2]["radius"] = -1
    with pytest.raises(ConfigError, match=r"x\.toml: \[trajectory\]\.segments\[2\]\.radius = -1: "
                                          r"must be a finite number > 0") as err:
        scenario_from_dict(d, source="x.toml")
    assert "\n" not in str(err.value)


def test_toml_round_trip():
    sc = load_scenario(ROOT / "scenarios" / "sequence.toml")
    text = scenario_to_toml(sc)
    again = scenario_from_dict(tomllib.loads(text), default_name=sc.name)
    assert again == sc and again.trajectory.segments == sc.trajectory.segments
    assert len(sc.trajectory.segments) == 6


def test_firmware_reference_is_the_trajectory():
    """Trajectory.function() (what codegen writes as wip_reference) bakes the same k."""
    tr = _traj()
    t = np.linspace(0.0, 10.0, 11)
    want = tr.evaluate(t)
    got = np.hstack([np.asarray(tr.function()(ti)) for ti in t])
    np.testing.assert_allclose(got[1], want["y_d"], atol=1e-12)


@pytest.mark.slow          # ~2 s warm; compiling the sequence loop cold takes about a minute
def test_shipped_scenario_is_tracked():
    """The corrected controller drives the shipped sequence on the paper's vehicle to its end
    (compiles the sequence loop once: cached under WIPCAS_CACHE_DIR afterwards)."""
    from wipcas.sim.run import simulate
    sc = load_scenario(ROOT / "scenarios" / "sequence.toml")
    res = simulate(sc)
    c = res.columns
    assert res.metrics["outcome"] in ("completed", "settled"), res.message
    err = np.hypot(c["x"] - c["x_d"], c["y"] - c["y_d"])
    assert np.max(err) < 1.0                                     # measured 0.72 m
    assert np.max(np.abs(c["theta"])) < 0.2                      # measured 0.065 rad
    x_end, y_end, _ = sc.trajectory.end_pose()
    assert math.hypot(c["x"][-1] - x_end, c["y"][-1] - y_end) < 0.15   # measured 0.046 m
    assert sc.sim.t_end > sc.trajectory.duration()


@pytest.mark.slow          # codegen + gcc: about 10 s
@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs gcc")
def test_generated_wip_reference_equals_the_trajectory(tmp_path):
    """`wipcas codegen` of the shipped sequence writes wip_reference (double and float32)
    that evaluates to Trajectory.evaluate (double: to round-off; float32: to 1e-5)."""
    import contextlib
    import ctypes
    import io
    import subprocess
    from wipcas.cli.app import main
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["codegen", "--config", "sequence", "--out", str(tmp_path / "fw"),
                     "--tau-max", "30"]) == 0
    sc = load_scenario(ROOT / "scenarios" / "sequence.toml")
    t = np.linspace(0.0, 30.0, 601)
    want = sc.trajectory.evaluate(t)
    for suf, real, tol in (("", ctypes.c_double, 1e-12), ("_f32", ctypes.c_float, 1e-5)):
        so = tmp_path / f"ref{suf}.so"
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(tmp_path / "fw" / f"wip_reference{suf}.c"),
                        "-o", str(so), "-lm"], check=True, timeout=120)
        fn = getattr(ctypes.CDLL(str(so)), f"wip_reference{suf}")
        tin, out = (real * 1)(), (real * 7)()
        arg = (ctypes.POINTER(real) * 1)(ctypes.cast(tin, ctypes.POINTER(real)))
        res = (ctypes.POINTER(real) * 1)(ctypes.cast(out, ctypes.POINTER(real)))
        got = []
        for ti in t:
            tin[0] = ti
            assert fn(arg, res, None, None, 0) == 0
            got.append(list(out))
        got = np.array(got).T
        for i, name in enumerate(want):
            np.testing.assert_allclose(got[i], want[name], atol=tol, err_msg=f"{name}{suf}")
