"""arm-none-eabi-size of the firmware objects, with the 64 KiB text budget (float).

  python arm_size.py [--size SIZE] FLOAT_OBJ... [--double DOUBLE_OBJ...]

Prints text/data/bss per object and the controller + plant text of each build;
fails (exit 1) if the float controller + plant text exceeds 64 KiB.
"""
from __future__ import annotations

import argparse
import subprocess
import sys

BUDGET_TEXT = 64 * 1024


def sizes(size: str, objs: list[str]) -> dict[str, tuple[int, int, int]]:
    out = subprocess.run([size, *objs], check=True, capture_output=True, text=True).stdout
    res = {}
    for line in out.splitlines()[1:]:
        f = line.split()
        res[f[5]] = (int(f[0]), int(f[1]), int(f[2]))
    return res


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="arm-none-eabi-size")
    ap.add_argument("objects", nargs="+", help="objects of the float build")
    ap.add_argument("--double", nargs="*", default=[], help="objects of the double build")
    a = ap.parse_args()
    # (argparse drops a bare "--", so the two lists need an option between them)
    f32, f64 = a.objects, a.double
    ok = True
    for label, objs in (("float", f32), ("double", f64)):
        if not objs:
            continue
        s = sizes(a.size, objs)
        print(f"arm-none-eabi-size ({label}):   text    data     bss  object")
        for o, (t, d, b) in s.items():
            print(f"  {t:28d} {d:7d} {b:7d}  {o}")
        cp = sum(t for o, (t, _, _) in s.items() if "controller_step" in o or "plant_step" in o)
        line = f"SIZE {label}: controller + plant text = {cp} B ({cp / 1024:.1f} KiB)"
        if label == "float":
            line += f", budget {BUDGET_TEXT // 1024} KiB: " + ("ok" if cp <= BUDGET_TEXT else "OVER")
            ok &= cp <= BUDGET_TEXT
        print(line)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
