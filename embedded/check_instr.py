"""Check the instruction counts a QEMU run of the firmware test printed (issue 17).

  python check_instr.py QEMU_LOG [--ipt R] [--budget NAME:PRECISION:MAX ...]

QEMU_LOG is the output of `run_qemu.sh -i firmware.elf` (wip_main.c).  It must hold

* one ``icount: R instructions per SysTick tick`` line with 1 <= R <= 1000 (-icount shift=0
  on mps2-an386 gives 40; 0 means SysTick did not count: QEMU without -icount); with
  ``--ipt R``, R within 0.1 % (the Makefile passes 40: 1 ns per instruction, 25 MHz SysTick;
  without -icount the ratio is a wall-clock one and differs);
* at least one ``INSTR <name> (<details>) (<precision>): N instructions/call`` line, and every
  such line (whatever the function: new lines are checked as they are added) with an integer
  count 1 <= N < 10,000,000;
* for each ``--budget NAME:PRECISION:MAX``: an INSTR line whose name (its first word) is NAME
  and whose precision is PRECISION, with N <= MAX.

Prints one line per INSTR line and exits 1 naming the first broken rule, else 0.
"""
from __future__ import annotations

import argparse
import re
import sys

ICOUNT = re.compile(r"^icount: (\S+) instructions per SysTick tick\s*$")
INSTR = re.compile(r"^INSTR (?P<label>.+) \((?P<prec>[a-z0-9]+)\): (?P<n>\S+) instructions/call\s*$")
IPT_RANGE = (1.0, 1000.0)
N_MAX = 10_000_000


def parse_budget(text: str) -> tuple[str, str, int]:
    """'wip_step:float:20000' -> ('wip_step', 'float', 20000)."""
    parts = text.split(":")
    if len(parts) != 3 or not parts[0] or not parts[1] or not parts[2].isdigit():
        raise argparse.ArgumentTypeError(
            f"--budget {text!r}: expected NAME:PRECISION:MAX (for example wip_step:float:20000)")
    return parts[0], parts[1], int(parts[2])


def check(text: str, budgets: list[tuple[str, str, int]], ipt_want: float | None = None) -> list[str]:
    """The broken rules (empty: all hold); prints the INSTR lines found."""
    errors = []
    ipts = [m.group(1) for m in map(ICOUNT.match, text.splitlines()) if m]
    if len(ipts) != 1:
        errors.append(f"expected one 'icount: ... instructions per SysTick tick' line, found {len(ipts)}")
    else:
        try:
            ipt = float(ipts[0])
        except ValueError:
            ipt = float("nan")
        if not IPT_RANGE[0] <= ipt <= IPT_RANGE[1]:
            errors.append(f"icount: {ipts[0]} instructions per SysTick tick is not in "
                          f"[{IPT_RANGE[0]:g}, {IPT_RANGE[1]:g}] (SysTick did not count "
                          "instructions: was QEMU run with -icount shift=0?)")
        elif ipt_want is not None and not abs(ipt - ipt_want) <= 1e-3 * ipt_want:
            errors.append(f"icount: {ipts[0]} instructions per SysTick tick, expected "
                          f"{ipt_want:g} (-icount shift=0 on mps2-an386)")
    rows = []
    for line in text.splitlines():
        if not line.startswith("INSTR "):
            continue
        m = INSTR.match(line)
        if m is None:
            errors.append(f"unreadable INSTR line: {line!r}")
            continue
        label, prec, n = m.group("label"), m.group("prec"), m.group("n")
        if not n.isdigit() or not 1 <= int(n) < N_MAX:
            errors.append(f"INSTR {label} ({prec}): {n} instructions/call is not a count in "
                          f"[1, {N_MAX:,})")
            continue
        rows.append((label.split()[0], prec, int(n), label))
        print(f"check_instr: {label} ({prec}): {int(n):,} instructions/call")
    if not rows and not any(e.startswith("INSTR") for e in errors):
        errors.append("no INSTR line: the firmware test printed no instruction counts")
    for name, prec, limit in budgets:
        hits = [r for r in rows if r[0] == name and r[1] == prec]
        if not hits:
            errors.append(f"budget {name}:{prec}:{limit}: no INSTR line for {name} ({prec})")
        for _, _, n, label in hits:
            if n > limit:
                errors.append(f"INSTR {label} ({prec}): {n:,} instructions/call is over the "
                              f"budget of {limit:,}")
            else:
                print(f"check_instr: {name} ({prec}) {n:,} <= budget {limit:,} "
                      f"({100.0 * n / limit:.0f} %)")
    return errors


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="output of run_qemu.sh -i firmware.elf")
    ap.add_argument("--ipt", type=float, default=None,
                    help="expected instructions per SysTick tick (within 0.1 %%)")
    ap.add_argument("--budget", type=parse_budget, action="append", default=[],
                    metavar="NAME:PRECISION:MAX")
    a = ap.parse_args(argv)
    try:
        text = open(a.log, encoding="utf-8", errors="replace").read()
    except OSError as err:
        print(f"check_instr: cannot read {a.log}: {err.strerror}", file=sys.stderr)
        return 2
    errors = check(text, a.budget, a.ipt)
    for e in errors:
        print(f"check_instr: FAIL {e}", file=sys.stderr)
    if not errors:
        print("check_instr: ok")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
