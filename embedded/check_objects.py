"""Check compiled objects of converted CasADi C files.

  python check_objects.py [--nm NM] [--objdump OBJDUMP] [--allow SYM ...] OBJ...

Fails (exit 1) unless, for every object:
  * `nm -u` lists only float libm symbols (wipcas.cgen.c_precision.LIBM_FLOAT_SYMBOLS),
    i.e. no malloc/printf/stdio, no double libm (sin, cos, ...);
  * no __aeabi_d* (soft-float double helpers) and no __aeabi_f2d/__aeabi_d2f;
  * with --objdump: no double-precision VFP instruction (vmov.f64, vadd.f64, vcvt.f64...).
With --double (objects of double-precision C): only libm (float or double) and, on
arm, the soft-float __aeabi_* helpers of libgcc; the double checks are skipped.
Prints the undefined symbols of each object.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys

from wipcas.cgen.c_precision import DOUBLE_TO_FLOAT, LIBM_FLOAT_SYMBOLS, undefined_symbols


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--nm", default="nm")
    ap.add_argument("--objdump")
    ap.add_argument("--allow", nargs="*", default=[])
    ap.add_argument("--double", action="store_true")
    ap.add_argument("objects", nargs="+")
    a = ap.parse_args()
    ok = True
    for obj in a.objects:
        und = undefined_symbols(obj, a.nm)
        allowed = LIBM_FLOAT_SYMBOLS | set(a.allow)
        if a.double:
            allowed |= set(DOUBLE_TO_FLOAT) | {"sincos", "exp10"}
            und_checked = {s for s in und if not s.startswith("__aeabi_")}
        else:
            und_checked = und
        bad = sorted(und_checked - allowed)
        dbl = [] if a.double else sorted(s for s in und if s in DOUBLE_TO_FLOAT or s.startswith("__aeabi_d")
                     or s in ("__aeabi_f2d", "__aeabi_d2f"))
        print(f"{obj}: nm -u: {' '.join(sorted(und)) or '(none)'}")
        if bad:
            print(f"  FAIL: undefined symbols outside libm: {' '.join(bad)}")
            ok = False
        if dbl:
            print(f"  FAIL: double-precision symbols: {' '.join(dbl)}")
            ok = False
        if a.objdump and not a.double:
            dis = subprocess.run([a.objdump, "-d", obj], check=True, capture_output=True,
                                 text=True).stdout
            f64 = [ln.strip() for ln in dis.splitlines() if re.search(r"\tv\w+\.f64", ln)]
            if f64:
                print(f"  FAIL: {len(f64)} double-precision FP instructions, e.g. {f64[0]}")
                ok = False
            else:
                print("  ok: no .f64 instructions, no __aeabi_d* calls")
        if not bad and not dbl:
            print("  ok: only libm" + ("" if a.double else " (float)"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
