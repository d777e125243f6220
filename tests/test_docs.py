"""The documentation (docs/, ``make docs``): the README is a front page whose former
sections all live on in the docs, every public name of the API reference has a docstring,
the generated pages come from the code, and the firmware guide agrees with the generated
header.  The Sphinx build itself is ``make docs`` (CI runs it), not a test."""
from __future__ import annotations

import importlib.util
import re
from dataclasses import fields
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def ext():
    """docs/_ext/wipcas_docs.py, the extension that writes the generated pages."""
    spec = importlib.util.spec_from_file_location("wipcas_docs", DOCS / "_ext" / "wipcas_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ------------------------------------------------------------------------- README
#: The sections of the README before it became a front page (issue 15), and the page each
#: moved to.  Nothing was dropped: each heading is a heading of its page.
MOVED = {
    "Other commands": "start/getting-started.md",
    "Layout": "dev/layout.md",
    "Orders and units (every function, header and file)": "guide/orders-and-units.md",
    "Validation against a rigid-body engine (`make validate`)": "theory/validation.md",
    "Actuation: `wheel` (the paper's) or `body` (motors on the chassis)": "theory/actuation.md",
    "What the derivation found (the paper against the derivation)": "theory/derivation.md",
    "Parameter and design choices (where the paper is silent)": "theory/parameters.md",
    "The corrected controller": "theory/corrected-controller.md",
    "Gains for your vehicle: `wipcas tune`": "guide/tune.md",
    'The LQR baseline (`variant = "lqr"`, not in the paper)': "theory/lqr.md",
    "LQR against the adaptive fuzzy controller (`wipcas compare`)": "guide/compare.md",
    "Scenario files": "guide/scenario-files.md",
    "The simulation core: parameterised, compiled, batched": "guide/simulation.md",
    "Command line, exit codes and run directories": "guide/cli.md",
    "Python API": "guide/python-api.md",
    "Robustness: `wipcas mc` (Monte Carlo) and `wipcas roa` (region of attraction)": "guide/studies.md",
    "Backends: this machine, or a Dask cluster": "guide/studies.md",
    "Firmware for your vehicle: `wipcas codegen`": "guide/firmware.md",
    "Embedded C and benchmarks": "dev/benchmarks.md",
}

#: Measured numbers of the old README that must have moved with their sections.
NUMBERS = {
    "theory/corrected-controller.md": ["falls at t = 1.13 s", "t = 8.99 s", "settles at 17.1 s"],
    "guide/studies.md": ["959 of 1000 runs settle", "94.5–97.0 %", "96.1 % (94.7–97.1 %)"],
    "guide/compare.md": ["corrected 40/40 (100 %", "lqr 10/40 (25 %, 14–40 %)"],
    "theory/validation.md": ["θ 1.8e-4", "ω 2.2e-3"],
    "dev/benchmarks.md": ["2,719 instructions", "5,359 instructions", "**20×**"],
    "guide/tune.md": ["| desktop | body | circle | lqr | 21.63 | settled | 1.63 | 0.181 | 0.0119 |"],
}


def _headings(text: str) -> set[str]:
    out, fence = set(), False
    for line in text.splitlines():
        if line.startswith("```"):
            fence = not fence
        elif not fence and (m := re.match(r"^#{1,6} (.+)$", line)):
            out.add(m.group(1).strip())
    return out


def test_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.encode("utf-8")) <= 10_500
    # CI runs the README's test command; the quick start states it and `make sim`
    assert "make test    #" in text and "make sim     #" in text
    for target in ("sim", "test", "test-fast", "docs"):
        assert re.search(rf"^{re.escape(target)}:", (ROOT / "Makefile").read_text(), re.M), target
    # every link into docs/ points at a page that exists
    links = re.findall(r"\]\((docs/[^)#]+)\)", text)
    assert links and all((ROOT / link).is_file() for link in links), links


@pytest.mark.parametrize("heading, page", sorted(MOVED.items()))
def test_each_former_readme_section_is_a_docs_page_heading(heading, page):
    readme = _headings((ROOT / "README.md").read_text(encoding="utf-8"))
    assert heading not in readme, f"{heading!r} is still a README section"
    assert heading in _headings((DOCS / page).read_text(encoding="utf-8")), (heading, page)


@pytest.mark.parametrize("page", sorted(NUMBERS))
def test_the_measured_numbers_moved_with_their_sections(page):
    text = (DOCS / page).read_text(encoding="utf-8")
    missing = [n for n in NUMBERS[page] if n not in text]
    assert not missing, (page, missing)


# ------------------------------------------------------------------------- API reference
def test_every_public_name_of_the_api_reference_has_a_docstring(ext):
    mods = ext.public_modules()
    assert {"wipcas", "wipcas.sim.scenario", "wipcas.io.config", "wipcas.cli.exitcodes"} <= set(mods)
    assert not any(m.startswith("wipcas._compat") or m.endswith("__main__") for m in mods)
    missing = ext.missing_docstrings()
    assert not missing, f"public names without a docstring: {missing}"


def test_the_docstring_check_sees_what_it_should(ext):
    """A name of ``__all__`` counts; so do public classes, their methods and properties, and
    the dataclass decorator's generated text is not a docstring."""
    names = ext.public_names("wipcas.io.config")
    assert names == list(importlib.import_module("wipcas.io.config").__all__)
    assert "Scenario" in ext.public_names("wipcas.sim.scenario")
    assert "paper" in ext.public_members(importlib.import_module("wipcas.sim.scenario").Scenario)

    from dataclasses import dataclass

    @dataclass
    class Bare:
        x: int
    assert ext._generated_dataclass_doc(Bare, Bare.__doc__)


# ------------------------------------------------------------------------- generated pages
def test_the_scenario_reference_is_generated_from_the_loader(ext):
    from wipcas.io import config
    from wipcas.sim.scenario import RTOL_RANGE, SimOptions
    page = ext.scenario_reference()
    for section in config.SECTIONS:
        if section != "name":
            assert f"## `[{section}]`" in page, section
    for f in fields(SimOptions):                        # every [sim] key, with its default
        assert re.search(rf"^\| `{f.name}` \| `", page, re.M), f.name
    # the loader's own words for a bound, and its choices
    assert f"must be from {RTOL_RANGE[0]:g} to {RTOL_RANGE[1]:g}" in page
    kinds = [k.value for k in type(SimOptions().integrator)]      # the integrator registry
    assert len(kinds) >= 2 and f"must be one of {kinds}" in page
    assert "| `q_theta` | `10.0` |" in page              # the lqr variant's gains too


def test_the_cli_reference_is_every_subcommands_help(ext):
    from wipcas.cli import app, exitcodes
    page = ext.cli_reference()
    for mod in app._subcommands():
        assert f"## `wipcas {mod.NAME}`" in page and mod.HELP.split()[0] in page
    codes = [c for c, _ in ext.exit_code_rows()]
    assert codes == sorted(codes) and {0, 2, 3, 4, 5, 69, 70, 74, 129, 130, 143} <= set(codes)
    assert all(f"| `{c}` |" in page for c in codes)
    assert str(exitcodes.INTERNAL) in page


def test_the_layer_table_is_the_tests(ext):
    spec = importlib.util.spec_from_file_location("layering", ROOT / "tests" / "test_layering.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert ext.layers() == mod.LAYERS


def test_feature_guides_are_a_glob_of_docs_pages(ext, tmp_path):
    assert "(No feature guide yet.)" in ext.feature_guides_page(tmp_path)
    (tmp_path / "guides").mkdir()
    (tmp_path / "index.md").write_text("# x\n")
    (tmp_path / "integrators.md").write_text("# Integrators\n")
    (tmp_path / "guides" / "controllers.md").write_text("# Controllers\n")
    page = ext.feature_guides_page(tmp_path)
    assert "/integrators\n" in page and "/guides/controllers\n" in page and "/index" not in page


# ------------------------------------------------------------------------- firmware guide
def test_the_firmware_guide_agrees_with_the_generated_header():
    guide = (ROOT / "wipcas" / "cgen" / "FIRMWARE.md").read_text(encoding="utf-8")
    header = (ROOT / "generated" / "c" / "wip_controller_dims.h").read_text()
    quoted = re.findall(r"`(WIP_N_\w+)` = (\d+)", guide)
    assert quoted, "the guide quotes no WIP_N_* size"
    for name, value in quoted:
        m = re.search(rf"#define {name} (\d+)", header)
        assert m and m.group(1) == value, (name, value, m and m.group(1))


def test_the_firmware_guide_is_package_data_and_codegen_names_it():
    from wipcas.cgen import firmware_guide
    assert firmware_guide().is_file() and firmware_guide().name == "FIRMWARE.md"
    setup = (ROOT / "setup.py").read_text()
    assert '"FIRMWARE.md"' in setup
    assert "firmware_guide()" in (ROOT / "wipcas" / "cli" / "commands" / "codegen.py").read_text()
