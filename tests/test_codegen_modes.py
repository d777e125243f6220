"""Issue 20, B7: `wipcas codegen` writes its files with the mode the umask gives (0644 under
umask 022), like every other file wipcas writes, not mkstemp's 0600."""
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _codegen(out, umask):
    return subprocess.run([sys.executable, "-m", "wipcas", "codegen", "--config",
                           str(ROOT / "scenarios" / "paper.toml"), "--tau-max", "50", "--out", str(out)],
                          capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: os.umask(umask))


@pytest.mark.parametrize("umask, want", [(0o022, 0o644), (0o027, 0o640)])
def test_codegen_files_follow_the_umask(tmp_path, umask, want):
    out = tmp_path / "fw"
    r = _codegen(out, umask)
    assert r.returncode == 0, r.stderr[-2000:]
    files = [p for p in out.rglob("*") if p.is_file()]
    assert any(p.suffix == ".c" for p in files) and any(p.suffix == ".h" for p in files)
    modes = {p.relative_to(out).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in files}
    wrong = {n: oct(m) for n, m in modes.items() if m != want}
    assert not wrong, f"want {oct(want)} under umask {oct(umask)}: {wrong}"
