"""wipcas installs: a wheel built from the repository carries the generated model and the
scenarios, and runs from a directory outside the repository.

The wheel is built (``pip wheel --no-deps --no-build-isolation``) from a copy of the
source tree in a temporary directory, installed with ``pip install --no-deps --target``
into another, and run with only that target on PYTHONPATH from a third directory; the
dependencies (CasADi, NumPy, ...) come from the test's own environment.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow          # builds and installs a wheel (~30-60 s)

ROOT = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__",
                                ".hypothesis", ".pytest_cache", "jit_tmp*")


def _run(cmd, cwd, env=None, timeout=300):
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0 or env is not None, f"{cmd} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    assert ROOT not in base.parents
    src, dist, site, work = base / "src", base / "dist", base / "site", base / "work"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", str(dist), str(src)], cwd=base)
    wheels = list(dist.glob("wipcas-*.whl"))
    assert len(wheels) == 1, wheels
    _run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
          "--target", str(site), str(wheels[0])], cwd=base)
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONPATH"] = str(site)
    env["MPLBACKEND"] = "Agg"
    return {"wheel": wheels[0], "site": site, "work": work, "env": env}


def test_wheel_carries_the_generated_model_and_the_scenarios(installed):
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    model = {p.name for p in (ROOT / "generated").glob("*.casadi")}
    assert model and {f"wipcas_generated/{n}" for n in model} <= names
    assert "wipcas_generated/c/wip_plant.c" in names
    assert "wipcas_generated/derivation_report.json" in names
    shipped = {p.relative_to(ROOT / "scenarios").as_posix() for p in (ROOT / "scenarios").rglob("*.toml")}
    assert {f"wipcas_scenarios/{n}" for n in shipped} <= names
    assert "wipcas/cgen/c/wip_firmware.c" in names     # the firmware API that codegen copies
    assert "wipcas/cgen/FIRMWARE.md" in names          # the firmware guide ships with it
    # one copy in the repository: nothing of generated/ lives inside the wipcas package
    assert not any(n.startswith("wipcas/generated/") for n in names)


def test_import_and_load_from_the_installed_copy(installed):
    code = ("import wipcas, wipcas.model.exported as m; print(wipcas.__file__); print(m.GENERATED_DIR); "
            "print(m.plant('derived', 'body').name())")
    proc = _run([sys.executable, "-c", code], cwd=installed["work"], env=installed["env"])
    assert proc.returncode == 0, proc.stderr
    pkg, gen, name = proc.stdout.split()
    site = str(installed["site"])
    assert pkg.startswith(site) and gen.startswith(site), proc.stdout
    assert name == "wip_plant_body"


def test_wipcas_sim_runs_outside_the_repository(installed):
    """The console script, a shipped scenario copied out and shortened, and a shipped
    scenario by name (the printed controller falls: exit 3, reported with its time)."""
    work, env = installed["work"], installed["env"]
    script = installed["site"] / "bin" / "wipcas"
    proc = _run([str(script), "scenarios"], cwd=work, env=env)
    assert proc.returncode == 0 and "paper" in proc.stdout.split(), proc.stderr
    proc = _run([str(script), "scenarios", "--copy", "paper", "--out", "mine.toml"], cwd=work, env=env)
    assert proc.returncode == 0, proc.stderr
    text = (work / "mine.toml").read_text()
    assert "t_end = 20.0" in text
    (work / "mine.toml").write_text(text.replace("t_end = 20.0", "t_end = 1.0"))
    proc = _run([str(script), "sim", "--config", "mine.toml", "--out", "run"], cwd=work, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (work / "run" / "metrics.json").is_file()
    proc = _run([str(script), "sim", "--config", "paper_printed", "--out", "printed"], cwd=work, env=env)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "fell" in proc.stdout and (work / "printed" / "metrics.json").is_file()
    proc = _run([str(script), "sim", "--config", "no_such", "--out", "x"], cwd=work, env=env)
    assert proc.returncode == 2 and "no_such" in proc.stderr and "paper" in proc.stderr


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_wipcas_codegen_runs_outside_the_repository(installed):
    """A pip-installed wipcas writes the firmware of a shipped vehicle (API from the package
    data of wipcas.cgen), and it compiles with -Werror."""
    work, env = installed["work"], installed["env"]
    script = installed["site"] / "bin" / "wipcas"
    proc = _run([str(script), "codegen", "--config", "vehicles/heavy_short_tuned", "--out", "fw"],
                cwd=work, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    fw = work / "fw"
    assert (fw / "wip_firmware.c").read_text() == (ROOT / "wipcas/cgen/c/wip_firmware.c").read_text()
    assert (fw / "wip_config_heavy_short.c").is_file()
    # codegen names the installed firmware guide, and it is there
    guide = Path(proc.stdout.strip().splitlines()[-1].rsplit(": ", 1)[1])
    assert guide.name == "FIRMWARE.md" and str(guide).startswith(str(installed["site"])), proc.stdout
    assert "wip_firmware.h" in guide.read_text()
    cc = subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-c",
                         *sorted(str(p) for p in fw.glob("*.c"))], cwd=work, capture_output=True,
                        text=True, timeout=300)
    assert cc.returncode == 0, cc.stderr[-3000:]
