# aobench — every target works on a fresh clone: it creates .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PROFILE ?= ci
SCENARIO ?= mag0

.PHONY: setup demo test test-slow bench bench-pets convergence clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/aobench demo $(SCENARIO) --profile $(PROFILE)

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q --runslow

bench: setup
	$(PY) -m suite.bench

bench-pets: setup
	$(PY) -m suite.bench_pets

convergence: setup
	$(PY) -m suite.convergence --profile $(if $(filter ci,$(PROFILE)),quick,$(PROFILE))

clean:
	rm -rf $(VENV) results/demo
