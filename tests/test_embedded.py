"""Issues 4 and 9: generated discrete controller/plant C, the firmware configured at run time
(`wipcas codegen`), firmware API, host and Cortex-M4F checks.

Builds into temporary directories with `make -C embedded BUILD=... SCENARIO=...` (gcc; the
QEMU part is skipped if arm-none-eabi-gcc or qemu-system-arm is missing): the paper scenario
and a user's vehicle (scenarios/vehicles/heavy_short_tuned.toml, gains from `wipcas tune`).
"""
from __future__ import annotations

import contextlib
import filecmp
import io
import math
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import importlib.util

import casadi as ca
import numpy as np
import pytest

from wipcas.sim import discrete

ROOT = Path(__file__).resolve().parents[1]
EMB = ROOT / "embedded"
GENC = ROOT / "generated" / "c"
_spec = importlib.util.spec_from_file_location("compare_host", EMB / "compare_host.py")
compare_host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_host)

need_gcc = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                              reason="gcc/make not installed")


PAPER = ROOT / "scenarios" / "paper.toml"
PAPER_TAU_MAX = 50.0
USER = ROOT / "scenarios" / "vehicles" / "heavy_short_tuned.toml"   # m_p = 8, l = 0.4, r = 0.1 ...


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """Build directory of the paper scenario."""
    return tmp_path_factory.mktemp("embedded_build")


@pytest.fixture(scope="module")
def user_build(tmp_path_factory):
    """Build directory of the user's vehicle."""
    return tmp_path_factory.mktemp("embedded_user")


def _scenario_args(build):
    if "embedded_user" in build.name:
        return [f"SCENARIO={USER}", "TAU_MAX=10"]
    return [f"SCENARIO={PAPER}", f"TAU_MAX={PAPER_TAU_MAX:g}"]


def make(build, *targets, timeout=300):
    r = subprocess.run(["make", "-s", "-C", str(EMB), f"BUILD={build}", f"PY={sys.executable}",
                        *_scenario_args(build), *targets],
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    return r.stdout


def codegen(config, out, *extra):
    return subprocess.run([sys.executable, "-m", "wipcas", "codegen", "--config", str(config),
                           "--out", str(out), *extra], capture_output=True, text=True, timeout=300)


# ------------------------------------------------------------------ Python side
@pytest.mark.parametrize("which", ["paper", "user"])
def test_step_function_is_controller_law(which):
    from wipcas.io.config import load_scenario
    sc = discrete.paper_scenario() if which == "paper" else load_scenario(USER)
    ctrl = sc.controller
    F = discrete.controller_step_function(sc)
    rng = np.random.default_rng(0)
    y = np.array([0.1, -0.2, 1.7, 0.05, 0.3, 0.1, -0.2])
    ref = np.asarray(sc.trajectory.function()(0.7)).ravel()
    a = ctrl.initial_adaptive() + 0.01 * rng.standard_normal(ctrl.n_adaptive)
    tau, a_dot, _ = ctrl.law(0.0, ca.DM(y), ca.DM(a), ca.DM(ref))
    tau_c, a_next = F(y, ref, a, 1e-3, ctrl.param_vector())
    np.testing.assert_allclose(np.asarray(tau_c).ravel(), np.asarray(tau).ravel(), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(np.asarray(a_next).ravel(), a + 1e-3 * np.asarray(a_dot).ravel(),
                               rtol=1e-13, atol=1e-15)
    a0 = np.asarray(discrete.controller_init_function(sc)(ctrl.param_vector())).ravel()
    np.testing.assert_allclose(a0, ctrl.initial_adaptive(), rtol=1e-15, atol=0)


def test_one_step_function_serves_every_vehicle():
    """The vehicle enters only through c: the paper and the user vehicle share the function."""
    from wipcas.io.config import load_scenario
    user = load_scenario(USER)
    paper = discrete.paper_scenario()
    assert user.controller.structure == paper.controller.structure
    F = discrete.controller_step_function(paper)
    assert str(F.serialize()) == str(discrete.controller_step_function(user).serialize())
    y = np.array([0.0, 0.0, 0.1, 0.05, 0.0, 0.0, 0.0])
    ref = np.asarray(user.trajectory.function()(0.0)).ravel()
    c_p, c_u = paper.controller.param_vector(), user.controller.param_vector()
    tau_p = np.asarray(F(y, ref, paper.controller.initial_adaptive(), 1e-3, c_p)[0]).ravel()
    tau_u = np.asarray(F(y, ref, user.controller.initial_adaptive(), 1e-3, c_u)[0]).ravel()
    assert np.all(np.abs(tau_p - tau_u) > 1e-3)      # c really changes the law


def test_plant_step_is_rk4_of_wip_plant():
    from wipcas.model import exported as model
    f = model.plant("derived")
    P = discrete.plant_step_function()
    x = np.array([0.0, 0.0, 0.3, 0.1, 0.5, 0.2, -0.1])
    u = np.array([1.0, -0.5])
    p = discrete.paper_scenario().vehicle.as_vector()
    h = 1e-3
    k1 = np.asarray(f(x, u, p)).ravel()
    k2 = np.asarray(f(x + h / 2 * k1, u, p)).ravel()
    k3 = np.asarray(f(x + h / 2 * k2, u, p)).ravel()
    k4 = np.asarray(f(x + h * k3, u, p)).ravel()
    np.testing.assert_allclose(np.asarray(P(x, u, p, h)).ravel(),
                               x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-14, atol=1e-15)


def test_generated_c_is_deterministic_and_committed(tmp_path):
    from wipcas.cgen.__main__ import COMMAND
    from wipcas.cgen.firmware import write_firmware
    written = write_firmware(tmp_path, command=COMMAND)
    names = sorted(p.name for p in written)
    assert "wip_controller_step_f32.c" in names and "wip_plant_step.h" in names
    for p in written:
        committed = GENC / p.name
        assert committed.is_file(), f"{committed} missing: run `make derive`"
        assert filecmp.cmp(p, committed, shallow=False), f"{p.name} differs from a fresh generation"
    src = (GENC / "wip_controller_step_f32.c").read_text()
    from wipcas.cgen.c_precision import double_math_calls, iter_double_literals
    assert not double_math_calls(src) and not list(iter_double_literals(src))
    assert "expf(" in src and "Generated by `make derive" in src


@pytest.mark.slow
@need_gcc
def test_generated_c_compiles_with_werror(tmp_path):
    """Every generated C file, and the firmware API, with -Wall -Wextra -Werror and no -Wno-..."""
    srcs = sorted(GENC.glob("*.c")) + [ROOT / "wipcas/cgen/c/wip_firmware.c"]
    for single in ("1", "0"):
        r = subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                            f"-DWIP_SINGLE={single}", f"-I{GENC}", "-c", *map(str, srcs)],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-4000:]
    assert len(list(tmp_path.glob("*.o"))) == len(srcs)


# ------------------------------------------------------------------ host C
def _host_loops(build, scenario, tau_max):
    from wipcas.io.config import load_scenario
    make(build, "gen", f"{build}/host/f64/wip_sim", f"{build}/host/f32/wip_sim")
    for v in ("f64", "f32"):
        r = subprocess.run(["./wip_sim", "-o", "wip_sim.csv"], cwd=build / "host" / v,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
    res, fails = compare_host.compare(load_scenario(scenario), build / "host/f64/wip_sim.csv",
                                      build / "host/f32/wip_sim.csv", tau_max=tau_max)
    print(res)
    assert not fails, fails
    assert res["double_vs_python_max"] <= 1e-9
    assert res["float_vs_double_max"] < 1e-3
    return res


@pytest.mark.slow
@need_gcc
def test_host_closed_loop_matches_python(build):
    _host_loops(build, PAPER, PAPER_TAU_MAX)


@pytest.mark.slow
@need_gcc
def test_host_closed_loop_of_a_user_vehicle_matches_python(user_build):
    """The firmware of `wipcas codegen` for a non-paper vehicle (tuned gains): the double C
    loop equals simulate_discrete within 1e-9, the float one settles."""
    res = _host_loops(user_build, USER, None)
    assert res["scenario"] == "heavy_short"
    # the codegen output the loop was built from is that vehicle's
    cfg = (user_build / "fw" / "wip_config_heavy_short.c").read_text()
    assert "(wip_real)8.0,  /* c[0] nominal.m_p */" in cfg and "(wip_real)10.0,  /* tau_max" in cfg


@pytest.mark.slow
@need_gcc
def test_firmware_bad_inputs_sanitizers_valgrind_and_symbols(build):
    make(build, "gen", *(f"{build}/host/{v}/wip_fwtest" for v in ("san_f32", "san_f64", "f32")),
         f"{build}/host/f32/wip_controller_step_f32.o", f"{build}/host/f32/wip_plant_step_f32.o",
         f"{build}/host/f64/wip_controller_step.o", f"{build}/host/f32/wip_firmware.o")
    for v in ("san_f32", "san_f64"):
        r = subprocess.run([str(build / "host" / v / "wip_fwtest")], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and " 0 failed" in r.stdout, r.stdout + r.stderr
        assert "bad inputs: 8 cases checked" in r.stdout
        # NULL before NOT_INIT, counters, config ranges at init and at every step, adaptive reset
        assert re.search(r"api contract: \d+ cases checked", r.stdout), r.stdout
    from wipcas.cgen.c_precision import LIBM_FLOAT_SYMBOLS, undefined_symbols
    for o in ("wip_controller_step_f32.o", "wip_plant_step_f32.o"):
        und = undefined_symbols(build / "host/f32" / o)
        assert und <= LIBM_FLOAT_SYMBOLS, und
    und = undefined_symbols(build / "host/f64/wip_controller_step.o")
    assert und <= {"sin", "cos", "exp", "tanh", "fmax", "fmin", "sincos"}, und
    und = undefined_symbols(build / "host/f32/wip_firmware.o")
    assert und <= {"wip_controller_step_f32", "wip_controller_init_f32"}, und
    if shutil.which("valgrind"):
        r = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                            str(build / "host/f32/wip_fwtest")], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-3000:]


# ------------------------------------------------------------------ Cortex-M4F
need_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None
                              or shutil.which("qemu-system-arm") is None,
                              reason="arm-none-eabi-gcc / qemu-system-arm not installed")


@pytest.mark.slow
@need_gcc
@need_arm
def test_cortex_m4f_qemu_budgets(user_build):
    """The user's vehicle on the Cortex-M4F: QEMU checks pass, every instruction count is a
    plausible count > 0 (check_instr.py), float wip_step <= 10,000 instructions, controller +
    plant text <= 64 KiB.  Without -icount the firmware's own check fails."""
    out = make(user_build, "gen", "arm", "qemu", timeout=600)
    print(out)
    assert out.count(" 0 failed") == 2, out
    assert out.count("check_instr: ok") == 2, out
    assert "icount: 40.000 instructions per SysTick tick" in out, out
    counts = [int(n) for n in re.findall(r"^INSTR .*: (\d+) instructions/call$", out, re.M)]
    assert len(counts) >= 6 and all(n > 0 for n in counts), out
    m = re.search(r"INSTR wip_step \(checks \+ controller \+ saturation\) \(float\): (\d+)", out)
    assert m and 1_000 <= int(m.group(1)) <= 10_000, out
    m = re.search(r"SIZE float: controller \+ plant text = (\d+) B", out)
    assert m and int(m.group(1)) <= 64 * 1024, out
    # SysTick without -icount reads 0 or counts wall-clock time: the firmware test fails
    r = subprocess.run(["sh", str(EMB / "qemu" / "run_qemu.sh"), "-t", "120",
                        str(user_build / "arm" / "f32" / "wip_fw.elf")],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 1, r.stdout
    assert "FAIL SysTick counts instructions, repeatably" in r.stdout, r.stdout


# ------------------------------------------------------------------ check_instr.py
GOOD_QEMU_LOG = """wip firmware test on mps2-an386 (Cortex-M4F), float
icount: 40.000 instructions per SysTick tick
INSTR wip_controller_step (float): 2817 instructions/call
INSTR wip_step (checks + controller + saturation) (float): 5490 instructions/call
INSTR plant RK4 step, double (test harness only) (float): 51349 instructions/call
133 passed, 0 failed
"""


_spec = importlib.util.spec_from_file_location("check_instr", EMB / "check_instr.py")
check_instr_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check_instr_mod)


@dataclass
class _Ran:
    returncode: int
    stdout: str
    stderr: str


def check_instr(tmp_path, text, *args):
    """check_instr.py's main() on a log holding ``text``: (exit status, stdout, stderr)."""
    log = tmp_path / "qemu.log"
    log.write_text(text)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = check_instr_mod.main([str(log), *args])
        except SystemExit as exc:          # argparse: a bad option
            rc = exc.code
    return _Ran(rc, out.getvalue(), err.getvalue())


def test_check_instr_accepts_plausible_counts_within_budget(tmp_path):
    r = check_instr(tmp_path, GOOD_QEMU_LOG, "--ipt", "40", "--budget", "wip_step:float:20000")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "wip_step (float) 5,490 <= budget 20,000" in r.stdout


@pytest.mark.parametrize("edit, why", [
    (("INSTR wip_step (checks + controller + saturation) (float): 5490",
      "INSTR wip_step (checks + controller + saturation) (float): 0"), "0 instructions/call"),
    (("INSTR wip_controller_step (float): 2817", "INSTR wip_controller_step (float): 0"),
     "wip_controller_step (float): 0 instructions/call"),          # any INSTR line, not only the budgeted one
    (("INSTR plant RK4 step, double (test harness only) (float): 51349",
      "INSTR plant RK4 step, double (test harness only) (float): -3"), "-3 instructions/call"),
    (("icount: 40.000", "icount: 0.000"), "SysTick did not count"),
    (("icount: 40.000", "icount: 35.727"), "expected 40"),          # wall-clock ratio
    (("icount: 40.000 instructions per SysTick tick\n", ""), "found 0"),
    (("5490 instructions", "20001 instructions"), "over the budget of 20,000"),
    (("INSTR wip_step (checks", "INSTR wip_stepper (checks"), "no INSTR line for wip_step (float)"),
    (("(float): 5490", "(double): 5490"), "no INSTR line for wip_step (float)"),
])
def test_check_instr_fails_on_a_zero_implausible_or_over_budget_count(tmp_path, edit, why):
    text = GOOD_QEMU_LOG.replace(*edit)
    assert text != GOOD_QEMU_LOG
    r = check_instr(tmp_path, text, "--ipt", "40", "--budget", "wip_step:float:20000")
    assert r.returncode == 1, r.stdout + r.stderr
    assert why in r.stderr, r.stderr


def test_check_instr_fails_without_any_count(tmp_path):
    text = "\n".join(l for l in GOOD_QEMU_LOG.splitlines() if not l.startswith("INSTR"))
    r = check_instr(tmp_path, text)
    assert r.returncode == 1 and "no INSTR line" in r.stderr, r.stderr
    r = check_instr(tmp_path, GOOD_QEMU_LOG, "--budget", "wip_step:20000")
    assert r.returncode == 2 and "NAME:PRECISION:MAX" in r.stderr, r.stderr


# ------------------------------------------------------------------ wipcas codegen
@pytest.mark.slow
@need_gcc
def test_codegen_writes_a_firmware_that_compiles_with_werror(tmp_path):
    from wipcas.io.config import load_scenario
    out = tmp_path / "fw"
    r = codegen(USER, out)
    assert r.returncode == 0, r.stdout + r.stderr
    names = {p.name for p in out.iterdir()}
    assert {"wip_config_heavy_short.c", "wip_config_heavy_short.h", "wip_firmware.c", "wip_firmware.h",
            "wip_controller_step_f32.c", "wip_controller_dims.h"} <= names
    for single in ("1", "0"):
        objs = tmp_path / f"o{single}"
        objs.mkdir()
        cc = subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-DWIP_SINGLE={single}",
                             "-c", *sorted(str(p) for p in out.glob("*.c"))],
                            cwd=objs, capture_output=True, text=True, timeout=300)
        assert cc.returncode == 0, cc.stderr[-4000:]
    # headers: the vehicle, the command, the argument order
    sc = load_scenario(USER)
    cmd = f"wipcas codegen --config {USER} --out {out}"
    for name in ("wip_config_heavy_short.c", "wip_controller_step_f32.h", "wip_controller_step.c"):
        head = (out / name).read_text().split("*/")[0]
        assert cmd in head and "'heavy_short'" in head and "m_p=8" in head, name
    ctrl_head = (out / "wip_controller_step_f32.h").read_text().split("*/")[0]
    assert "wip_controller_step_f32(y, ref, a, dt, c)" in ctrl_head
    assert f"c[{sc.controller.structure.n_c}] = [" + ", ".join(sc.controller.param_names()) + "]" in ctrl_head
    # the configuration holds exactly Controller.param_vector()
    cfg = (out / "wip_config_heavy_short.c").read_text()
    vals = [float(v) for v in re.findall(r"\(wip_real\)([-0-9.e+]+),  /\* c\[", cfg)]
    np.testing.assert_array_equal(vals, sc.controller.param_vector())


def _body(path):
    text = path.read_text()
    return text[text.index("*/") + 2:]


@pytest.mark.slow
def test_codegen_controller_is_the_committed_image(tmp_path):
    """One image serves any vehicle: the controller C written for a user vehicle is the one
    `make derive` committed for the paper, byte for byte below the header."""
    r = codegen(USER, tmp_path / "fw")
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("wip_controller_step.c", "wip_controller_step_f32.c", "wip_controller_step_f32.h",
                 "wip_controller_dims.h"):
        assert _body(tmp_path / "fw" / name) == _body(GENC / name), name
    assert (tmp_path / "fw" / "wip_firmware.c").read_text() == \
        (ROOT / "wipcas/cgen/c/wip_firmware.c").read_text()


@pytest.mark.slow
def test_codegen_refuses_a_configuration_out_of_range(tmp_path):
    text = USER.read_text().replace("k1 = 20.11535771943833", "k1 = 2e7")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    r = codegen(bad, tmp_path / "fw")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "k1 = 20000000.0" in r.stderr and "[1e-09, 1e+06]" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "fw").exists()
    # no torque limit in the scenario and none given: refused, naming both ways out
    r = codegen(PAPER, tmp_path / "fw")
    assert r.returncode == 2 and "torque_limit" in r.stderr and "--tau-max" in r.stderr, r.stderr
    r = codegen(PAPER, tmp_path / "fw", "--tau-max", "1e5")
    assert r.returncode == 2 and "tau_max = 100000.0" in r.stderr, r.stderr
    r = codegen(PAPER, tmp_path / "fw", "--tau-max", "50", "--dt", "1e30")
    assert r.returncode == 2 and "dt = 1e+30" in r.stderr, r.stderr
    assert not (tmp_path / "fw").exists()


# ------------------------------------------------------------------ wip_init trial steps (issue 14 §9)
def _bad_trial_configs():
    """In range, but the float controller overflows 0.1 off the operating point: large
    gains (k2, lambda3, gamma2, c_v = 1e6) on the paper vehicle, and the same with a tiny
    wheel (J_w = 1.6e-9 kg*m^2, r = 1 mm), which overflows already 0.01 off it."""
    from wipcas.cgen.config import firmware_config
    base = firmware_config(discrete.paper_scenario(), tau_max=PAPER_TAU_MAX)
    names = list(base.c_names)
    gains = {"k2": 1e6, "lambda3": 1e6, "gamma2": 1e6, "c_v": 1e6}
    wheel = {**gains, "nominal.J_w": 1.6e-9, "nominal.r": 1e-3}
    out = {}
    for label, change in (("gains_1e6", gains), ("tiny_wheel", wheel)):
        c = list(base.c)
        for k, v in change.items():
            c[names.index(k)] = v
        out[label] = (base.values()[:4], c)
    return out


def _shipped_firmware_configs():
    """Every shipped scenario of the committed controller structure (the paper's)."""
    from wipcas.io import shipped as scenario_files
    from wipcas.cgen.config import firmware_config
    from wipcas.io.config import load_scenario
    paper = discrete.firmware_controller(discrete.paper_scenario()).structure
    out = {}
    for name in scenario_files.names():
        try:
            sc = load_scenario(name)
            if discrete.firmware_controller(sc).structure != paper:
                continue
            cfg = firmware_config(sc, tau_max=None if math.isfinite(sc.controller.torque_limit)
                                  else PAPER_TAU_MAX)
        except ValueError:      # lqr/printed, or a vehicle without tuned gains
            continue
        out[name.replace("/", "_")] = (cfg.values()[:4], list(cfg.c))
    assert {"paper", "vehicles_heavy_short_tuned"} <= set(out), out.keys()
    return out


_TRIAL_MAIN = r"""
#include <stdio.h>
#include "wip_firmware.h"
static wip_ctx ctx;
static void one(const char *name, const double s[4], const double c[WIP_N_C])
{
    wip_config cfg;
    wip_real y[WIP_N_STATE] = {0}, ref[WIP_N_REF] = {0}, tau[2] = {1, 1};
    int i, st, st2;
    cfg.dt = (wip_real)s[0]; cfg.tau_max = (wip_real)s[1];
    cfg.fall_limit = (wip_real)s[2]; cfg.input_limit = (wip_real)s[3];
    for (i = 0; i < WIP_N_C; i++) cfg.c[i] = (wip_real)c[i];
    st = wip_init(&ctx, &cfg);
    y[3] = (wip_real)0.01;
    st2 = wip_step(&ctx, y, ref, tau);
    printf("%s %s %s %s %d %g %g\n", name, wip_status_name(st), wip_config_field_name(ctx.bad_field),
           wip_status_name(st2), ctx.last_status, (double)tau[0], (double)tau[1]);
}
int main(void)
{
"""


@need_gcc
@pytest.mark.parametrize("single", ["1", "0"])
def test_wip_init_rejects_a_configuration_no_step_can_use(tmp_path, single):
    """wip_init's trial steps: the float firmware refuses, with WIP_ERR_INIT_NUMERIC, an
    in-range configuration whose controller is not finite 0.1 off the operating point (on
    main it returned WIP_OK and every later step near there WIP_ERR_NUMERIC); every shipped
    configuration is still accepted and steps.  The double build has the range for both."""
    bad, good = _bad_trial_configs(), _shipped_firmware_configs()
    body = []
    for label, (s, c) in {**bad, **good}.items():
        body.append(f'    {{ static const double s[4] = {{{", ".join(map(repr, s))}}};\n'
                    f'      static const double c[WIP_N_C] = {{{", ".join(map(repr, c))}}};\n'
                    f'      one("{label}", s, c); }}')
    src = tmp_path / "trial.c"
    src.write_text(_TRIAL_MAIN + "\n".join(body) + "\n    return 0;\n}\n")
    fw = ROOT / "wipcas/cgen/c"
    ctrl = GENC / ("wip_controller_step_f32.c" if single == "1" else "wip_controller_step.c")
    exe = tmp_path / "trial"
    cc = subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
                         "-fno-tree-loop-distribute-patterns", f"-DWIP_SINGLE={single}",
                         f"-I{GENC}", f"-I{fw}", str(src), str(fw / "wip_firmware.c"), str(ctrl),
                         "-lm", "-o", str(exe)], capture_output=True, text=True, timeout=300)
    assert cc.returncode == 0, cc.stderr[-4000:]
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = {ln.split()[0]: ln.split()[1:] for ln in r.stdout.splitlines()}
    assert set(rows) == set(bad) | set(good), r.stdout
    for label in good:        # accepted, and the first step computes a torque
        init, field, step, last, t0, t1 = rows[label]
        assert (init, field, step) == ("WIP_OK", "none", "WIP_OK"), (label, rows[label])
        assert float(t0) != 0.0 or float(t1) != 0.0, (label, rows[label])
    for label in bad:
        init, field, step, last, t0, t1 = rows[label]
        if single == "1":     # refused: ctx stays uninitialised, no torque
            assert (init, field, step) == ("WIP_ERR_INIT_NUMERIC", "none", "WIP_ERR_NOT_INIT"), \
                (label, rows[label])
            assert (float(t0), float(t1)) == (0.0, 0.0)
        else:                 # double: finite, so accepted
            assert (init, step) == ("WIP_OK", "WIP_OK"), (label, rows[label])


@pytest.mark.slow
@need_gcc
@need_arm
def test_wip_step_sensors_host_sanitizers_and_qemu(user_build):
    """Issue 16: `make -C embedded sensors` for the user's vehicle: the replay of the Python
    model's sensor loop (counters wrapping past INT32_MAX) is exact in double and within
    1e-4 in float, every bad sensor input gives its status and zero duty, on the host plain
    and under ASan/UBSan and on QEMU; wip_step_sensors <= 20,000 instructions (float)."""
    out = make(user_build, "sensors", timeout=600)
    print(out)
    runs = re.findall(r"(\d+) passed, (\d+) failed", out)
    assert len(runs) == 5 and all(int(f) == 0 and int(p) > 300 for p, f in runs)   # 4 host + QEMU
    errs = [float(e) for e in re.findall(r"max \|duty - model\| = ([0-9.e+-]+)", out)]
    assert len(errs) == 5 and sorted(errs)[:2] == [0.0, 0.0] and max(errs) < 1e-4
    assert out.count("bad sensor inputs: 12 cases checked") == 5
    n = int(re.search(r"INSTR wip_step_sensors .*\(float\): (\d+) instructions/call", out).group(1))
    assert 1000 < n <= 20000
