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

# The main job: what the explainer says (xaer explain), then DQN-PER against XADQN HOW+WHY
# on GridDrive-Medium (3 seeds each, two runs at a time, about 4 minutes here), scored side
# by side and plotted. Complete runs under runs/main are kept: delete it to train afresh.
MAIN_STEPS ?= 3e5
MAIN_SEEDS ?= 3
run: $(VENV)/.runtime
	$(VENV)/bin/xaer explain --episodes 100
	$(VENV)/bin/xaer grid --tasks xaer/GridDrive-Medium-v0 --algos dqn \
		--variants baseline,how+why --seeds $(MAIN_SEEDS) --steps $(MAIN_STEPS) --workers 2 --root runs/main
	$(VENV)/bin/xaer table runs/main
	$(VENV)/bin/xaer plot runs/main --out runs/main/curves.png

test: $(VENV)/.dev
	$(VENV)/bin/ruff check src tests
	$(PY) -m pytest

test-slow: $(VENV)/.dev
	$(PY) -m pytest -m slow

bench: $(VENV)/.dev
	$(VENV)/bin/xaer bench culture
	$(VENV)/bin/xaer bench env
	$(VENV)/bin/xaer bench replay
	$(VENV)/bin/xaer bench train
