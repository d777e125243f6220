# wipcas: `make sim` (main job) and `make test` (whole suite) work on a fresh clone
# with nothing but python3.  Everything else is installed into .venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all setup derive check-generated sim test embedded bench clean

all: derive

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test,bench]'
	touch $(STAMP)

setup: $(STAMP)

## derive: SymPy derivation, checks against the paper, report, CasADi + C export into generated/
derive: $(STAMP)
	$(PY) -m derive --out generated

## check-generated: regenerate into a temporary directory and compare with generated/
check-generated: $(STAMP)
	$(PY) -m derive --check generated

## sim: the paper scenario, both controller variants, into out/
sim: $(STAMP)
	$(PY) -m wipcas sim --config scenarios/paper.toml --out out/paper_corrected
	$(PY) -m wipcas sim --config scenarios/paper_printed.toml --out out/paper_printed

## test: the whole suite
test: $(STAMP)
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) out build
