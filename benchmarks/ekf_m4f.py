"""Instructions per call of the generated estimator steps on a Cortex-M4F (QEMU mps2-an386,
``-icount shift=0``: one guest instruction per ns of virtual time, counted with SysTick as
embedded/qemu/icount.h describes), float32 C (wipcas.cgen.c_precision: sinf/cosf, float
literals), arm-none-eabi-gcc -O2 -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard.

    .venv/bin/python benchmarks/ekf_m4f.py [--out DIR]

Prints, per kind, the SX instruction count (n_instructions of the CasADi Function) and the
measured Cortex-M4 instructions per step (the mean of 16 calls, less an empty call's loop;
inputs: the init state and a sample at rest, so the libm calls take their usual path).
An instruction count is not a cycle count: on a real M4F, VDIV.F32 takes 14 cycles,
loads 2, and flash wait states add more; the 20,000 budget of issue 16 is in instructions.
Needs arm-none-eabi-gcc (+ newlib nano) and qemu-system-arm.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from wipcas.cgen.c_precision import generate_c
from wipcas.control import estimator as est
from wipcas.model.params import Params

ROOT = Path(__file__).resolve().parents[1]
QEMU_DIR = ROOT / "embedded" / "qemu"
ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
N_CALLS = 16


class _Sensors:
    imu_height, encoder_cpr, gyro_bias_walk, imu_rate_hz = 0.3, 4096.0, 1e-4, 1000.0
    gyro_noise, accel_noise = 0.005, 0.05
    gyro_noise_density = accel_noise_density = None


def _inputs(kind: str):
    P = Params.paper()
    if kind == "ekf":
        e = est.Ekf(accel_process_std=0.05, yaw_process_std=0.05, pitch_process_std=0.2,
                    init_tilt_std=0.05, init_speed_std=0.1, init_rate_std=0.05,
                    gyro_bias_std=0.02)
        q = e.param_vector(1e-3, _Sensors(), P)
    else:
        q = est.Complementary(crossover_hz=0.5).param_vector(1e-3, 4096.0, P.r, P.d)
    meas = np.array([0.0, 0.01, 0.0, 0.1, 0.0, P.g, 1.0, 1.0])
    z = np.asarray(est.init_function(kind)(meas, [0, 0, 0], q)).ravel()
    return z, meas, np.array([0.1, 0.1]), np.asarray(q, dtype=float)


def _arr(name, v):
    return f"static const float {name}[{len(v)}] = {{" + ", ".join(
        f"{float(x)!r}f" for x in v) + "};\n"


MAIN = r"""
#include <stdint.h>
#include "semihost.h"
#include "icount.h"
#include "{hdr}"
{arrays}
static float z_out[{nz}], y_out[7];
static float w[4096];
static casadi_int iw[64];
typedef int (*fn)(const float **, float **, casadi_int *, float *, int);
static fn volatile f_est;
static int noop(const float **a, float **r, casadi_int *i, float *w_, int m)
{{ (void)a; (void)r; (void)i; (void)w_; (void)m; return 0; }}
static uint32_t loop(fn f)
{{
    const float *arg[4] = {{z_in, meas_in, u_in, q_in}};
    float *res[2] = {{z_out, y_out}};
    uint32_t t0, t1; int k;
    f_est = f;
    t0 = icount_now();
    for (k = 0; k < {n}; k++) (void)f_est(arg, res, iw, w, 0);
    t1 = icount_now();
    return icount_ticks(t0, t1);
}}
int main(void)
{{
    float ipt;
    uint32_t a, b;
    icount_init();
    ipt = icount_calibrate();
    a = loop({fname});
    b = loop(noop);
    sh_puts("INSTR_PER_CALL "); sh_put_uint((unsigned long)((float)(a - b) * ipt / {n}.0f));
    sh_puts(" Y0 "); sh_put_float(y_out[3], 7); sh_puts("\n");
    sh_flush();
    sh_exit(0);
}}
"""


def measure(kind: str, out: Path) -> dict:
    F = est.function(kind)
    c, h = generate_c([F], f"est_{kind}", out, precision="single")
    z, meas, u, q = _inputs(kind)
    arrays = (_arr("z_in", z) + _arr("meas_in", meas) + _arr("u_in", u) + _arr("q_in", q))
    sz_w, sz_iw = F.sz_w(), F.sz_iw()
    assert sz_w <= 4096 and sz_iw <= 64, (sz_w, sz_iw)
    main = out / f"main_{kind}.c"
    main.write_text(MAIN.format(hdr=h.name, arrays=arrays, nz=F.size1_out(0), n=N_CALLS,
                                fname=F.name()))
    elf = out / f"est_{kind}.elf"
    srcs = [main, c] + [QEMU_DIR / f for f in ("startup.c", "semihost.c", "icount.c")]
    subprocess.run(["arm-none-eabi-gcc", "-std=c99", "-O2", *ARCH, "-ffunction-sections",
                    "-fdata-sections", "-fno-tree-loop-distribute-patterns", f"-I{QEMU_DIR}",
                    f"-I{out}", *map(str, srcs), "-nostartfiles", "-T",
                    str(QEMU_DIR / "mps2_an386.ld"), "--specs=nano.specs",
                    "-Wl,--gc-sections", "-lm", "-o", str(elf)], check=True, timeout=600)
    run = subprocess.run(["sh", str(QEMU_DIR / "run_qemu.sh"), "-i", "-t", "120", str(elf)],
                         capture_output=True, text=True, timeout=200)
    m = re.search(r"INSTR_PER_CALL (\d+)", run.stdout)
    if run.returncode != 0 or not m:
        raise RuntimeError(f"QEMU run failed ({run.returncode}): {run.stdout}{run.stderr}")
    size = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True,
                          text=True).stdout
    text = sum(int(x) for x in re.findall(r"^\.text\s+(\d+)", size, re.M))
    return {"kind": kind, "sx_instructions": F.n_instructions(),
            "m4_instructions": int(m.group(1)), "work_floats": sz_w,
            "elf_text_bytes": text}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="build directory (default: a temp dir)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        for kind in ("complementary", "ekf"):
            r = measure(kind, out)
            print(f"{r['kind']:14s} SX instructions {r['sx_instructions']:6d}   Cortex-M4 "
                  f"instructions/step {r['m4_instructions']:7d}   work {r['work_floats']} floats"
                  f"   .text (ELF) {r['elf_text_bytes']} B")


if __name__ == "__main__":
    main()
