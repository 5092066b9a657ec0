# labkit: two commands on a fresh machine.
#   make lab   - set up and open the course (simulated motor by default)
#   make test  - set up and run every test: unit, firmware, hardware-in-the-loop, notebooks
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
export MPLBACKEND := Agg

.PHONY: lab test firmware system-deps venv dev lab-deps bench clean mutate

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

venv: $(BIN)/python

$(VENV)/.dev-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

$(VENV)/.lab-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[lab,dev]'
	touch $@

dev: $(VENV)/.dev-installed
lab-deps: $(VENV)/.lab-installed

system-deps:
	@bash scripts/system-deps.sh

firmware: system-deps
	$(MAKE) -C firmware

test: dev firmware
	$(BIN)/ruff check labkit tests benchmarks
	$(BIN)/python -m pytest -q -p no:cacheprovider tests --nbval-lax notebooks

# JupyterLab refuses to run as root unless told; lab PCs and this CI run as root.
ROOT_FLAG := $(if $(filter 0,$(shell id -u)),--allow-root,)

lab: lab-deps firmware
	MPLBACKEND=module://matplotlib_inline.backend_inline $(BIN)/jupyter lab --notebook-dir=notebooks $(ROOT_FLAG) $(LAB_ARGS)

bench: dev
	$(BIN)/python benchmarks/run_all.py

# Mutation testing of the kernel, the PI, the verdict rule and the grader's checks (slow: see
# scripts/mutate.py for the times); prints the survivors and the kill rate per area.
# `make mutate AREAS="controller rule"` runs some; MUTATE_ARGS=--full every kernel/grader mutant.
$(VENV)/.mutate-installed: pyproject.toml | $(VENV)/.dev-installed
	$(BIN)/pip install -q -e '.[dev,mutate]'
	touch $@

mutate: dev $(VENV)/.mutate-installed
	nice -n 10 $(BIN)/python scripts/mutate.py $(MUTATE_ARGS) $(AREAS)

clean:
	rm -rf $(VENV) firmware/build
