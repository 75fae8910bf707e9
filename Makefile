# Two commands: `make run` (the main job) and `make test` (the default test suite).
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
# The exact versions of every venv here (pyproject.toml declares ranges): see its header
LOCK := requirements/lock.txt

.PHONY: run test test-slow test-oldest test-newest test-portable lint docs bench report

$(VENV)/.runtime: pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c $(LOCK) -e .
	touch $@

$(VENV)/.dev: pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c $(LOCK) -e ".[dev]"
	touch $(VENV)/.runtime $@

# The main job: what the explainer says (xaer explain), then SAC-PER against XASAC HOW+WHY on
# GraphDrive-Medium (3 seeds each, two runs at a time, about 6 minutes here), scored side by
# side and plotted: the setting where the study of docs/reproduction.md finds XAER ahead.
# `make run MAIN_TASK=xaer/GridDrive-Medium-v0 MAIN_ALGO=dqn MAIN_STEPS=3e5` runs the DQN
# comparison on GridDrive instead. Complete runs under runs/main are kept: delete it to train
# afresh.
MAIN_TASK ?= xaer/GraphDrive-Medium-v0
MAIN_ALGO ?= sac
MAIN_STEPS ?= 6e5
MAIN_SEEDS ?= 3
run: $(VENV)/.runtime
	@date +%s > $(VENV)/.run-started
	$(VENV)/bin/xaer explain --episodes 100
	$(VENV)/bin/xaer grid --tasks $(MAIN_TASK) --algos $(MAIN_ALGO) \
		--variants baseline,how+why --seeds $(MAIN_SEEDS) --steps $(MAIN_STEPS) --workers 2 --root runs/main
	$(VENV)/bin/xaer table runs/main --mean
	$(VENV)/bin/xaer table runs/main --stats
	$(VENV)/bin/xaer plot runs/main --mean --out runs/main/curves.png
	@echo "make run: $$(( $$(date +%s) - $$(cat $(VENV)/.run-started) )) s of wall time on" \
		"$$(nproc) cores of$$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2)"

test: $(VENV)/.dev
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/mypy
	$(PY) -m pytest

test-slow: $(VENV)/.dev
	$(PY) -m pytest -m slow

lint: $(VENV)/.dev
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/mypy

# The documentation site (mkdocs.yml): the guides of docs/ and an API reference from the
# docstrings, built into build/site with --strict, so that a link to a missing page or
# anchor, a page left out of the nav or a docstring it cannot read fails the build. CI runs
# it after make test. (Not --quiet: with it, mkdocs 1.6 counts no warnings and --strict
# passes everything.)
docs: $(VENV)/.dev
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

# The fast suite on the oldest versions pyproject.toml allows (requirements/oldest.txt: each
# lower bound exactly), in a venv of its own, built afresh when either file changes; xaer goes
# in without its dependencies, then `pip check` holds the set against pyproject's ranges. Its
# own numba cache keeps the kernels compiled by the two numba versions apart.
OLDEST ?= .venv-oldest
$(OLDEST)/.oldest: pyproject.toml requirements/oldest.txt
	$(PYTHON) -m venv --clear $(OLDEST)
	$(OLDEST)/bin/python -m pip install -q --upgrade pip
	$(OLDEST)/bin/python -m pip install -q -r requirements/oldest.txt
	$(OLDEST)/bin/python -m pip install -q --no-deps -e .
	$(OLDEST)/bin/python -m pip check
	touch $@

test-oldest: $(OLDEST)/.oldest
	NUMBA_CACHE_DIR=$(OLDEST)/numba-cache $(OLDEST)/bin/python -m pytest

# The fast suite on the newest releases pip picks for every dependency within pyproject.toml's
# ranges (the dev extras included), in a venv of its own, built afresh when either file
# changes; requirements/newest.txt holds back only what a machine cannot take (torch==2.13.0,
# the one CPU build on this project's machines). Not in CI: it tells what the next lock
# would meet. Its venv's versions: .venv-newest/freeze.txt.
NEWEST ?= .venv-newest
$(NEWEST)/.newest: pyproject.toml requirements/newest.txt
	$(PYTHON) -m venv --clear $(NEWEST)
	$(NEWEST)/bin/python -m pip install -q --upgrade pip
	$(NEWEST)/bin/python -m pip install -q -c requirements/newest.txt -e ".[dev]"
	$(NEWEST)/bin/python -m pip check
	$(NEWEST)/bin/python -m pip freeze --exclude-editable > $(NEWEST)/freeze.txt
	touch $@

test-newest: $(NEWEST)/.newest
	NUMBA_CACHE_DIR=$(NEWEST)/numba-cache $(NEWEST)/bin/python -m pytest

# The fast suite on this machine as if its CPU had fewer instruction sets, one pass per level:
# PyTorch's own kernels (ATEN_CPU_CAPABILITY), oneDNN's (ONEDNN_MAX_CPU_ISA), MKL's
# (MKL_ENABLE_INSTRUCTIONS) and numba's (NUMBA_CPU_NAME, each level with a kernel cache of its
# own) held to that level. What passes here passes on any x86-64 CPU that has the level.
PORTABLE_LEVELS ?= baseline avx2
PORTABLE_baseline := ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41 \
	MKL_ENABLE_INSTRUCTIONS=SSE4_2 NUMBA_CPU_NAME=generic
PORTABLE_avx2 := ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2 \
	NUMBA_CPU_NAME=haswell
test-portable: $(VENV)/.dev
	@for level in $(PORTABLE_LEVELS); do \
		case $$level in \
			baseline) settings="$(PORTABLE_baseline)";; \
			avx2) settings="$(PORTABLE_avx2)";; \
			*) echo "unknown level $$level: baseline or avx2"; exit 2;; \
		esac; \
		echo "test-portable, $$level: $$settings"; \
		env $$settings NUMBA_CACHE_DIR=$(VENV)/numba-cache-$$level $(PY) -m pytest -p no:cacheprovider \
			|| exit 1; \
	done

bench: $(VENV)/.dev
	$(VENV)/bin/xaer bench culture
	$(VENV)/bin/xaer bench env
	$(VENV)/bin/xaer bench replay
	$(VENV)/bin/xaer bench train

# The study's arms, one line each: the `xaer grid` arguments that made results/study/<arm>.
# `make study-<arm>` trains it under runs/study/<arm> (two runs at a time; complete runs are
# skipped, so it resumes) and summarises it into results/study/<arm>. Run a long arm from a
# fixed commit in its own worktree (docs/training.md, "Provenance").
GRID_DQN_MEDIUM := --tasks xaer/GridDrive-Medium-v0 --algos dqn
ARM_modern := $(GRID_DQN_MEDIUM) --variants baseline,how+why --seeds 5 --steps 1e6
ARM_paper := $(GRID_DQN_MEDIUM) --variants baseline,how+why --seeds 5 --steps 1e6 --set preset=paper
ARM_xi3 := $(GRID_DQN_MEDIUM) --variants how+why --seeds 3 --steps 1e6 --set xi=3
ARM_xi100 := $(GRID_DQN_MEDIUM) --variants how+why --seeds 5 --steps 1e6 --set xi=100
ARM_eviction-reference := $(GRID_DQN_MEDIUM) --variants how+why --seeds 3 --steps 1e6 \
	--set eviction=reference
ARM_insert-computed := $(GRID_DQN_MEDIUM) --variants how+why --seeds 3 --steps 1e6 \
	--set insert_priority=computed
ARM_one-env := $(GRID_DQN_MEDIUM) --variants baseline,how+why --seeds 3 --steps 1e6 --set num_envs=1
ARM_hard := --tasks xaer/GridDrive-Hard-v0 --algos dqn --variants baseline,how+why --seeds 5 --steps 1e6
ARM_hard-paper := --tasks xaer/GridDrive-Hard-v0 --algos dqn --variants baseline,how+why --seeds 5 \
	--steps 1e6 --set preset=paper
ARM_sac := --tasks xaer/GraphDrive-Easy-v0,xaer/GraphDrive-Medium-v0 --algos sac \
	--variants baseline,how+why --seeds 5 --steps 1e6
ARM_sac-xi100 := --tasks xaer/GraphDrive-Medium-v0 --algos sac --variants how+why --seeds 5 \
	--steps 1e6 --set xi=100
ARM_sac-5m := --tasks xaer/GraphDrive-Medium-v0 --algos sac --variants baseline,how+why --seeds 5 \
	--steps 5e6
# Declared in docs/reproduction.md before its first run: sac-5m on fresh seeds.
ARM_sac-5m-replication := --tasks xaer/GraphDrive-Medium-v0 --algos sac \
	--variants baseline,how+why --seeds 5,6,7,8,9 --steps 5e6
ARM_sac-5m-xi100 := --tasks xaer/GraphDrive-Medium-v0 --algos sac --variants how+why --seeds 3 \
	--steps 5e6 --set xi=100
ARM_sac-easy-5m := --tasks xaer/GraphDrive-Easy-v0 --algos sac --variants baseline,how+why \
	--seeds 3 --steps 5e6
ARM_paper-5m := $(GRID_DQN_MEDIUM) --variants baseline,how+why --seeds 3 --steps 5e6 --set preset=paper
# Table I breadth at 10^6 steps (modern preset, xi null: 1 for DQN and TD3, 3 for SAC).
SPARSE := -Sparse-v0
OTHER_VARIANTS := --variants how,why,how+why-sans-simplicity --seeds 3 --steps 1e6
# One arm per Table I row never run before: baseline and HOW+WHY, 3 seeds each.
ROWS := --variants baseline,how+why --seeds 3 --steps 1e6
ARM_table1-dqn-easy := --tasks xaer/GridDrive-Easy-v0 --algos dqn $(ROWS)
# The TD3 arms below ran before TD3's target_update option existed, with the target updates
# delayed with the actor: DELAYED keeps them re-runnable as they were.
DELAYED := --set 'agent={target_update: delayed}'
ARM_table1-td3-easy := --tasks xaer/GraphDrive-Easy-v0 --algos td3 $(ROWS) $(DELAYED)
ARM_table1-td3-medium := --tasks xaer/GraphDrive-Medium-v0 --algos td3 $(ROWS) $(DELAYED)
ARM_table1-td3-hard := --tasks xaer/GraphDrive-Hard-v0 --algos td3 $(ROWS) $(DELAYED)
ARM_table1-td3-easy-sparse := --tasks xaer/GraphDrive-Easy$(SPARSE) --algos td3 $(ROWS) \
	$(DELAYED)
ARM_table1-td3-medium-sparse := --tasks xaer/GraphDrive-Medium$(SPARSE) --algos td3 \
	$(ROWS) $(DELAYED)
ARM_table1-td3-hard-sparse := --tasks xaer/GraphDrive-Hard$(SPARSE) --algos td3 \
	$(ROWS) $(DELAYED)
ARM_table1-sac-hard := --tasks xaer/GraphDrive-Hard-v0 --algos sac $(ROWS)
ARM_table1-sac-easy-sparse := --tasks xaer/GraphDrive-Easy$(SPARSE) --algos sac $(ROWS)
ARM_table1-sac-medium-sparse := --tasks xaer/GraphDrive-Medium$(SPARSE) --algos sac $(ROWS)
ARM_table1-sac-hard-sparse := --tasks xaer/GraphDrive-Hard$(SPARSE) --algos sac $(ROWS)
ARM_table1-variants-dqn := $(GRID_DQN_MEDIUM) $(OTHER_VARIANTS)
ARM_table1-variants-sac := --tasks xaer/GraphDrive-Medium-v0 --algos sac $(OTHER_VARIANTS)
ARM_table1-variants-td3 := --tasks xaer/GraphDrive-Medium-v0 --algos td3 $(OTHER_VARIANTS) \
	$(DELAYED)
# TD3 on GraphDrive-Medium again with RLlib 1.2's target updates, after every gradient step.
ARM_td3-medium-every-step := --tasks xaer/GraphDrive-Medium-v0 --algos td3 $(ROWS)
# TD3 with a penalty on its actor's pre-tanh output, which keeps it off the action bounds
# (docs/reproduction.md, "Why TD3 stops driving"); trained from 3f53ddc.
ARM_td3-medium-penalty := --tasks xaer/GraphDrive-Medium-v0 --algos td3 $(ROWS) \
	--set 'agent={preactivation_penalty: 0.01}'
# Event tables (SSET) on sac-5m's cell, declared in docs/reproduction.md ("Against event
# tables") before its first run: one table per regulation-breaking label, at the shares and
# capacities HOW+WHY gave those clusters in sac-5m, each event step alone (history 1).
REGULATION := not_following_regulation
SSET_EVENTS := $(REGULATION):is_motorway,$(REGULATION):has_stop_sign,$(REGULATION):has_school,$(REGULATION):single_lane,$(REGULATION):town_road
ARM_sset-5m := --tasks xaer/GraphDrive-Medium-v0 --algos sac --variants sset --seeds 5 --steps 5e6 \
	--set 'sset_events=$(SSET_EVENTS)' --set sset_shares=0.018 --set sset_capacities=0.027 \
	--set sset_history=1
# The precision study (docs/benchmarks.md): fp32 against bf16 learners, HOW+WHY, 5 seeds of
# 10^6 steps each, on a CPU that computes bf16 natively (AVX512_BF16 or AMX; elsewhere torch
# emulates bf16 at a fifteenth of fp32's speed). `make study-precision` trains all four arms.
PRECISION_DQN := $(GRID_DQN_MEDIUM) --variants how+why --seeds 5 --steps 1e6
PRECISION_SAC := --tasks xaer/GraphDrive-Medium-v0 --algos sac --variants how+why --seeds 5 \
	--steps 1e6
ARM_precision-dqn-fp32 := $(PRECISION_DQN) --set 'agent={precision: fp32}'
ARM_precision-dqn-bf16 := $(PRECISION_DQN) --set 'agent={precision: bf16}'
ARM_precision-sac-fp32 := $(PRECISION_SAC) --set 'agent={precision: fp32}'
ARM_precision-sac-bf16 := $(PRECISION_SAC) --set 'agent={precision: bf16}'
study-precision:
	@grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo || { echo "study-precision: this CPU has" \
		"neither AVX512_BF16 nor AMX, so bf16 would be emulated; run it on one that has"; exit 2; }
	$(MAKE) study-precision-dqn-fp32 study-precision-dqn-bf16 study-precision-sac-fp32 \
		study-precision-sac-bf16
study-%: $(VENV)/.runtime
	@test -n "$(ARM_$*)" || { echo "no arm named $*: see the ARM_ lines of the Makefile"; exit 2; }
	$(VENV)/bin/xaer grid $(ARM_$*) --workers 2 --root runs/study/$*
	$(VENV)/bin/xaer summarize runs/study/$* --out results/study/$*

# The study of docs/reproduction.md, regenerated from the run summaries under results/ (no
# training): the tables with IQM, bootstrap CIs and probability of improvement (by the paper's
# score, the best region mean and the area under the curve), the label rates, and figures.
STUDY := results/study
STATS := --stats
ABLATION := $(wildcard $(STUDY)/xi3 $(STUDY)/xi100 $(STUDY)/eviction-reference \
	$(STUDY)/insert-computed $(STUDY)/one-env)
HARD := $(STUDY)/hard $(wildcard $(STUDY)/hard-paper)
SAC := $(STUDY)/sac $(wildcard $(STUDY)/sac-xi100)
TABLE1 := $(wildcard $(STUDY)/table1-*)
TABLE1_ROWS := $(wildcard $(STUDY)/table1-dqn-easy $(STUDY)/table1-td3-* $(STUDY)/table1-sac-*)
SAC_5M := $(STUDY)/sac $(wildcard $(STUDY)/sac-5m $(STUDY)/sac-5m-xi100 $(STUDY)/sac-easy-5m)
PAPER_5M := $(STUDY)/paper $(wildcard $(STUDY)/paper-5m)
# sset-5m against sac-5m, as declared: the primary measure (Holm over its two comparisons),
# then every measure, the label rates over the last 10% of steps, and the curves.
SSET_5M := $(STUDY)/sac-5m $(STUDY)/sset-5m
define SSET_REPORT
$(VENV)/bin/xaer table $(SSET_5M) --stats --baseline-variant sset --measures final --holm \
		--into docs/reproduction.md --block sset-5m-primary
	$(VENV)/bin/xaer table $(SSET_5M) --stats --baseline-variant sset --holm \
		--into docs/reproduction.md --block sset-5m
	$(VENV)/bin/xaer table $(SSET_5M) --labels --last 0.1 --into docs/reproduction.md \
		--block sset-5m-labels
	$(VENV)/bin/xaer plot $(SSET_5M) --mean --out docs/figures/sset-5m-curves.png
endef
# Every comparison the study made, each arm against the baseline arm it agrees with most on
# these fields (the replication, the precision study and sset-5m are tallied on their own).
ARM_FIELDS := preset,num_envs,total_steps,xi,eviction,insert_priority,agent.target_update,agent.preactivation_penalty
TALLIED := $(filter-out $(STUDY)/sac-5m-replication $(STUDY)/precision-% $(STUDY)/sset-5m,$(wildcard $(STUDY)/*))
report: $(VENV)/.runtime
	$(VENV)/bin/xaer table $(STUDY)/modern $(STUDY)/hard $(STUDY)/sac $(TABLE1) --table1 \
		--into docs/reproduction.md --block table1
	$(VENV)/bin/xaer table $(TALLIED) --stats --tally --label-by $(ARM_FIELDS) \
		--into docs/reproduction.md --block tally
	$(if $(TABLE1_ROWS),$(VENV)/bin/xaer table $(TABLE1_ROWS) $(STATS))
	$(VENV)/bin/xaer table $(STUDY)/sac $(wildcard $(STUDY)/table1-variants-sac) $(STATS)
	$(if $(wildcard $(STUDY)/table1-variants-td3),$(VENV)/bin/xaer table \
		$(STUDY)/table1-variants-td3 $(STATS) --baseline-variant why)
	$(VENV)/bin/xaer table $(STUDY)/modern $(STUDY)/paper $(STATS) --label-by preset
	$(VENV)/bin/xaer table $(STUDY)/modern $(ABLATION) $(STATS) \
		--label-by xi,eviction,insert_priority,num_envs
	$(VENV)/bin/xaer table $(STUDY)/modern $(STUDY)/paper --labels --last 0.2 --label-by preset
	$(VENV)/bin/xaer plot $(STUDY)/modern $(STUDY)/paper --label-by preset \
		--out docs/figures/study-curves.png
	$(VENV)/bin/xaer plot $(STUDY)/modern $(STUDY)/paper --label-by preset --clusters \
		--out docs/figures/study-clusters.png
	$(VENV)/bin/xaer plot $(STUDY)/modern $(ABLATION) --label-by xi,eviction,insert_priority,num_envs \
		--out docs/figures/ablation-curves.png
	$(VENV)/bin/xaer table $(HARD) $(STATS) --label-by preset
	$(VENV)/bin/xaer plot $(HARD) --label-by preset --out docs/figures/hard-curves.png
	$(VENV)/bin/xaer plot $(HARD) --label-by preset --clusters \
		--out docs/figures/hard-clusters.png
	$(VENV)/bin/xaer table $(SAC) $(STATS)
	$(VENV)/bin/xaer table $(SAC) --labels --last 0.2
	$(VENV)/bin/xaer plot $(SAC) --mean --out docs/figures/sac-curves.png
	$(VENV)/bin/xaer plot $(SAC) --clusters --out docs/figures/sac-clusters.png
	$(VENV)/bin/xaer table $(SAC_5M) $(STATS) --label-by total_steps,xi
	$(VENV)/bin/xaer table $(SAC_5M) --labels --last 0.1 --label-by total_steps,xi
	$(VENV)/bin/xaer plot $(SAC_5M) --mean --label-by total_steps,xi \
		--out docs/figures/sac-5m-curves.png
	$(if $(wildcard $(STUDY)/sset-5m),$(SSET_REPORT))
	$(VENV)/bin/xaer table $(PAPER_5M) $(STATS) --label-by total_steps
	$(VENV)/bin/xaer table $(wildcard $(STUDY)/paper-5m) --labels --last 0.1
	$(VENV)/bin/xaer plot $(PAPER_5M) --mean --label-by total_steps \
		--out docs/figures/paper-5m-curves.png
