# labkit: two commands on a fresh machine.
#   make lab   - set up and open the course (simulated motor by default)
#   make test  - set up and run every test: unit, firmware, hardware-in-the-loop, notebooks, browser, hub
#   make check - lint and the fast unit tests (the edit loop)
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
export MPLBACKEND := Agg

.PHONY: lab test check discovery firmware system-deps venv dev lab-deps bench clean mutate update hub hub-deps

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

venv: $(BIN)/python

$(VENV)/.dev-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

# JupyterLab defaults the course needs (deploy/lab/README.md: widget state saved in the notebook),
# where JupyterLab reads them: <venv>/share/jupyter/lab/settings/overrides.d/
LAB_OVERRIDE := share/jupyter/lab/settings/overrides.d/labkit.json
$(VENV)/$(LAB_OVERRIDE): deploy/lab/labkit.json | $(BIN)/python
	install -D -m 644 $< $@

dev: $(VENV)/.dev-installed $(VENV)/$(LAB_OVERRIDE)
# the dev install has JupyterLab (the browser tests use it): `make lab` installs nothing more
lab-deps: dev

system-deps:
	@bash scripts/system-deps.sh

firmware: system-deps
	$(MAKE) -C firmware

# The tests on TEST_WORKERS pytest-xdist workers (which tests run together, and in what order:
# tests/conftest.py): the browser tests in two groups of lessons (a Chromium page each, one shared
# JupyterLab; they mostly wait on the page, so two workers more than cores keep the cores busy),
# nbval on the notebooks, the rest. Then ALONE the fast-simulated Arduino of tests/test_hil_harness.py
# (its simulation outruns a host that waits for a core, and the board's watchdog latches a fault).
# Both parts always run; make test fails if either failed. The setup (the two venvs, the proxy, the
# firmware) is built in parallel too: on a fresh clone it is half the time.
CORES := $(shell nproc 2>/dev/null || echo 2)
TEST_WORKERS ?= $(shell echo $$(( $(CORES) + 2 )))
XDIST := -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder
ALONE := tests/test_hil_harness.py tests/test_axis_hil.py
test:
	@$(MAKE) --no-print-directory -j3 dev firmware hub-deps
	$(BIN)/ruff check labkit tests benchmarks scripts
	status=0; \
	$(BIN)/python -m pytest -q -p no:cacheprovider --durations=20 $(XDIST) -m "not discovery" tests \
	    $(addprefix --ignore=,$(ALONE)) --nbval-lax notebooks || status=$$?; \
	$(BIN)/python -m pytest -q -p no:cacheprovider -m "not discovery" $(ALONE) || status=$$?; \
	exit $$status

# The edit loop (at most a minute here): lint, then the fast unit tests on every core, without the
# browser, the notebooks, the class hub, the simulated Arduino and the diagnosis searches (tests
# marked slow in tests/conftest.py). `make test` runs everything.
check: dev firmware
	$(BIN)/ruff check labkit tests benchmarks scripts
	$(BIN)/python -m pytest -q -p no:cacheprovider -n $(CORES) -m "not (slow or browser or discovery)" tests

# labkit diagnose scored on the independent reference corpus (tests/refsim; issue 9's gate, see the
# README's corpus section). It passes; it is not in `make test` because it takes 5-13 min here.
discovery: dev
	$(BIN)/python -m pytest -q -p no:cacheprovider -m discovery tests

# JupyterLab refuses to run as root unless told; lab PCs and this CI run as root.
ROOT_FLAG := $(if $(filter 0,$(shell id -u)),--allow-root,)

# the student works in a copy (WORK, ignored by git) of notebooks/: the committed lessons stay clean.
# scripts/lab.py starts JupyterLab there, its log in $(WORK)/.jupyterlab.log, and prints the address
# with its token as the last line. LAB_ARGS go to `jupyter lab` (README: port and token).
WORK ?= work
lab: lab-deps firmware update
	MPLBACKEND=module://matplotlib_inline.backend_inline $(BIN)/python scripts/lab.py $(WORK) $(ROOT_FLAG) $(LAB_ARGS)

# create the working copy, or bring new lesson versions in (a lesson you changed gets its new version next to it)
update: dev
	$(BIN)/labkit lessons update --course notebooks --work $(WORK)

# a class on one JupyterHub (deploy/hub/README.md): make hub CLASS=class.csv [HUB_ARGS=--create-users]
# The students' environment is its own venv from a world-readable Python (students must run it).
HUB_PY   ?= /usr/bin/python3
HUB_VENV := deploy/hub/venv
$(HUB_VENV)/.installed: pyproject.toml
	$(HUB_PY) -m venv $(HUB_VENV)
	$(HUB_VENV)/bin/pip install -q -e '.[hub]'
	chmod -R a+rX $(HUB_VENV)
	touch $@
deploy/hub/node_modules/.bin/configurable-http-proxy: deploy/hub/package.json
	npm install --prefix deploy/hub --no-audit --no-fund --loglevel=error
	touch $@
$(HUB_VENV)/$(LAB_OVERRIDE): deploy/lab/labkit.json $(HUB_VENV)/.installed
	install -D -m 644 $< $@
hub-deps: system-deps $(HUB_VENV)/.installed $(HUB_VENV)/$(LAB_OVERRIDE) deploy/hub/node_modules/.bin/configurable-http-proxy
hub: hub-deps
	@test -n "$(CLASS)" || { echo "make hub: give the class list: make hub CLASS=class.csv" >&2; exit 2; }
	$(HUB_VENV)/bin/python deploy/hub/run_hub.py --class $(CLASS) $(HUB_ARGS)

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
