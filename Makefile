# Two commands: `make run` (the main job) and `make test` (the default test suite).
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3

.PHONY: run test test-slow lint bench report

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

# The study of docs/reproduction.md, regenerated from the run summaries under results/ (no
# training): the tables with IQM, bootstrap CIs and probability of improvement, and figures.
STUDY := results/study
ABLATION := $(wildcard $(STUDY)/xi3 $(STUDY)/xi100 $(STUDY)/eviction-reference \
	$(STUDY)/insert-computed $(STUDY)/one-env)
HARD := $(STUDY)/hard $(wildcard $(STUDY)/hard-paper)
report: $(VENV)/.runtime
	$(VENV)/bin/xaer table $(STUDY)/modern $(STUDY)/paper --stats --mean --label-by preset
	$(VENV)/bin/xaer table $(STUDY)/modern $(ABLATION) --stats --mean \
		--label-by xi,eviction,insert_priority,num_envs
	$(VENV)/bin/xaer plot $(STUDY)/modern $(STUDY)/paper --label-by preset \
		--out docs/figures/study-curves.png
	$(VENV)/bin/xaer plot $(STUDY)/modern $(STUDY)/paper --label-by preset --clusters \
		--out docs/figures/study-clusters.png
	$(VENV)/bin/xaer plot $(STUDY)/modern $(ABLATION) --label-by xi,eviction,insert_priority,num_envs \
		--out docs/figures/ablation-curves.png
	$(VENV)/bin/xaer table $(HARD) --stats --mean --label-by preset
	$(VENV)/bin/xaer plot $(HARD) --label-by preset --out docs/figures/hard-curves.png
	$(VENV)/bin/xaer plot $(HARD) --label-by preset --clusters \
		--out docs/figures/hard-clusters.png
