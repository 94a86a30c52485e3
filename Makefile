# biorob-ocp: two set-up commands work on a fresh machine: `make plan` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CONFIG ?= configs/pick_place.yaml
OUT ?= out
PY_SOURCES := biorob_ocp sim problems tests bench examples docs/conf.py docs/_ext

.PHONY: install plan test lint docs bench campaign clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

# plan the default task with every method (the robust OCP takes the longest), simulate and verify
# each, print the comparison table, write plots and out/report.html; then gate on the optimal plan
METHODS := filtered-cubic ruckig toppra shaped optimal robust
plan: $(STAMP)
	$(BIN)/biorob-ocp compare $(CONFIG) --out $(OUT) $(foreach m,$(METHODS),--method $(m))
	$(BIN)/biorob-ocp check $(CONFIG) --out $(OUT)/check --junit $(OUT)/check/junit.xml
	@echo "report (table, plots, 3-D animation; opens offline): $(OUT)/report.html"

# the suite on every core; tests that share an expensive plan run on one worker (xdist_group)
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check $(PY_SOURCES)
	$(BIN)/ruff format --check $(PY_SOURCES)

# the docs site, offline, warnings as errors: docs/_build/html
docs: $(STAMP)
	$(BIN)/python -m sphinx -b html -W --keep-going -n -q docs docs/_build/html

bench: $(STAMP)
	$(BIN)/python bench/run.py

# random tasks and malformed configs against the CLI, on Dask; counts per outcome (long: an hour or more)
campaign: $(STAMP)
	$(BIN)/python bench/campaign.py --tasks 500 --configs 200

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info docs/_build
