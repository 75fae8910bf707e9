# Two commands: `make run` (the main job) and `make test` (the default test suite).
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3

.PHONY: run test test-slow lint bench

$(VENV)/.runtime: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.dev: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $(VENV)/.runtime $@

run: $(VENV)/.runtime
	$(VENV)/bin/xaer explain

test: $(VENV)/.dev
	$(VENV)/bin/ruff check src tests
	$(PY) -m pytest

test-slow: $(VENV)/.dev
	$(PY) -m pytest -m slow

bench: $(VENV)/.dev
	$(VENV)/bin/xaer bench env
	$(VENV)/bin/xaer bench replay
