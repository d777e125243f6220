# wipcas: `make sim` (main job) and `make test` (whole suite) work on a fresh clone
# with nothing but python3.  Everything else is installed into .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: all setup derive check-generated sim test test-fast validate docs embedded bench tune-vehicles clean

all: derive

$(STAMP): pyproject.toml setup.py constraints.txt Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test,bench,cluster,pandas]'
	touch $(STAMP)

setup: $(STAMP)

# the docs extra (Sphinx, MyST, sphinx-gallery, furo), installed into .venv only for `make docs`
DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP) pyproject.toml constraints.txt
	$(PY) -m pip install -q -c constraints.txt -e '.[test,bench,cluster,pandas,docs]'
	touch $(DOCS_STAMP)

## derive: SymPy derivation, checks against the paper, report, CasADi export into generated/
## (derive/), then the C of the model and of the firmware into generated/c (wipcas/cgen/)
derive: $(STAMP)
	$(PY) -m derive --out generated
	$(PY) -m wipcas.cgen --generated generated

## check-generated: regenerate into a temporary directory and compare with generated/, byte by byte
check-generated: $(STAMP)
	$(PY) -m derive --check generated
	$(PY) -m wipcas.cgen --check generated

## sim: the paper scenario, both controller variants (and claim (e) from a wrong g-hat_omega(0)), into out/
## (the printed controller falls: exit 3 is its expected result; any other failure stops make)
sim: $(STAMP)
	$(PY) -m wipcas sim --config scenarios/paper.toml --out out/paper_corrected
	$(PY) -m wipcas sim --config scenarios/paper_printed.toml --out out/paper_printed; \
	  rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 3 ] || exit $$rc
	$(PY) -m wipcas sim --config scenarios/paper_ghat0.toml --out out/paper_ghat0
	$(PY) -m wipcas claims --runs out/paper_corrected out/paper_printed out/paper_ghat0 --out out/claims.md

## test: the whole suite on two pytest-xdist workers (the regeneration check runs beside them),
## then the MuJoCo cross-check
test: $(STAMP)
	$(PY) -m pytest -q -n 2
	$(MAKE) validate

## test-fast: the suite without the tests marked slow (pytest -m "not slow"; docs/dev/testing.md)
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 -m "not slow"

## validate: the derived plant against MuJoCo (a rigid-body engine), table of deviations
validate: $(STAMP)
	$(PY) -m wipcas.analysis.validate

## docs: the documentation site into build/docs/html (Sphinx, warnings are errors; the
## tutorials in docs/tutorials_src/ are executed during the build; offline)
docs: $(DOCS_STAMP)
	rm -rf build/docs docs/tutorials docs/api/generated
	SOURCE_DATE_EPOCH=$$(git log -1 --format=%ct 2>/dev/null || echo 0) \
	  WIPCAS_CACHE_DIR=$${WIPCAS_CACHE_DIR:-$(abspath build/docs-cache)} \
	  $(PY) -m sphinx -W --keep-going -q -b html docs build/docs/html
	@echo "docs: build/docs/html/index.html"

## embedded: host C closed loop and Cortex-M4F firmware under QEMU, for the paper vehicle and a
## user's (scenarios/vehicles/heavy_short_tuned.toml); installs the toolchain if missing
embedded: $(STAMP)
	@command -v arm-none-eabi-gcc >/dev/null && command -v qemu-system-arm >/dev/null \
	  && command -v valgrind >/dev/null && test -e /usr/lib/arm-none-eabi/newlib || { \
	  echo "installing gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind (apt-get)"; \
	  $(SUDO) apt-get update -q && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q \
	    gcc make gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm valgrind; }
	$(MAKE) -C embedded all PY=$(abspath $(PY))
	$(MAKE) -C embedded all PY=$(abspath $(PY)) BUILD=build/heavy_short \
	  SCENARIO=$(abspath scenarios/vehicles/heavy_short_tuned.toml) TAU_MAX=10

## bench: benchmarks (not tests), results in benchmarks/results.json
bench: $(STAMP)
	$(PY) -m benchmarks.run

## tune-vehicles: `wipcas tune` on scenarios/vehicles/ (line, circle, each actuation), table into out/vehicles/
tune-vehicles: $(STAMP)
	$(PY) -m benchmarks.vehicles --out out/vehicles

clean:
	rm -rf $(VENV) out build
