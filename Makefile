# Entry points a person types. Every target creates or refreshes the virtual environment it
# needs, so each works from a fresh clone. See README.md.
SHELL := /bin/bash
.ONESHELL:
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3.11
ifeq ($(shell command -v $(PYTHON) 2>/dev/null),)
PYTHON := python3
endif
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := hanoi-env nsm-agent vla-agent energy-meter
PYPROJECTS := pyproject.toml $(foreach p,$(PACKAGES),packages/$(p)/pyproject.toml)
# A CPU build of torch lies in /opt/wheels on these machines; prefer it where a package
# needs torch but not lerobot (lerobot pins torch<2.11 and then pulls a CUDA build).
export PIP_FIND_LINKS ?= $(wildcard /opt/wheels)
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
TORCH_CPU := torch==2.13.0
PYTEST_ARGS ?=
# Test processes (pytest-xdist): 2 on these 2-core machines; files stay whole on one worker
# (--dist loadfile), so module fixtures (a collection, a trained model) are built once.
# PYTEST_JOBS=0 runs everything in this process.
PYTEST_JOBS ?= 2
XDIST = -n $(PYTEST_JOBS) --dist loadfile
# venvs made before pytest-xdist joined the dev tools get it here
ENSURE_XDIST = $(BIN)/python -c "import xdist" 2>/dev/null || $(BIN)/pip install --quiet pytest-xdist

# Which extras the all-in-one dev environment installs per package.
EXTRAS_hanoi-env := test,plots,datasets,ray
EXTRAS_nsm-agent := test,fast-downward,train,skills
EXTRAS_vla-agent := test,smolvla,serve,openpi,planners
EXTRAS_energy-meter := test,gym,plot
# Extras each package is tested with when installed alone (the CI matrix).
ALONE_hanoi-env := test
ALONE_nsm-agent := test
ALONE_vla-agent := test
ALONE_energy-meter := test
# Test folder per package.
TESTS_hanoi-env := tests/hanoi_env
TESTS_nsm-agent := tests/nsm_agent
TESTS_vla-agent := tests/vla_agent
TESTS_energy-meter := tests/energy_meter
# Packages whose alone-venv needs torch (and may take the CPU build).
NEEDS_TORCH := hanoi-env nsm-agent

# The NSM model shipped inside nsm-agent, and the collection it is trained on.
NSM_DATA := data/nsm-100
NSM_MODEL := packages/nsm-agent/src/nsm_agent/models/default
# The paper's data budget: a model trained the same way on nsm-50's 50 demonstrations only
# (an ablation row of docs/RESULTS.md; kept outside the package, which ships the nsm-100 model).
NSM50_DATA := data/nsm-50
NSM50_MODEL := models/nsm-50

# The learned baselines of the comparison's other side (docs/RESULTS.md, Table II): ACT from
# scratch, end-to-end and planner-guided (the command as a vector), on vla-300 rendered at
# 128x128 (LIBERO's size: a quarter of the backbone's compute at 256), sized to train on a
# CPU. Resumable: rerunning continues each training from its last checkpoint. The data are
# LeRobot's AV1 (--vcodec libsvtav1), the encoding the baselines were first collected with.
BASELINE_DATA := data/vla-300-128
BASELINE_OUT := outputs/baselines
BASELINE_MODES ?= e2e pg  # e.g. `make train-baselines BASELINE_MODES=pg` for one baseline
BASELINE_STEPS ?= 20000
BASELINE_OPTS = --policy act --full --steps $(BASELINE_STEPS) --batch-size 8 --lr 1e-4 --warmup-steps 500 \
	--save-freq 2500 --log-freq 100 --action-horizon 50 --policy-opt dim_model=256 \
	--policy-opt dim_feedforward=1024 --policy-opt n_heads=8

.PHONY: help setup test test-slow lint demo bench reproduce train train-nsm50 train-baselines eval-baselines clean $(addprefix test-,$(PACKAGES))

help:
	@echo "make setup          venv (.venv) with all four packages editable + dev tools"
	@echo "make demo           the main job: an end-to-end run of the benchmark (see README)"
	@echo "make test           the whole test suite (slow tests excluded)"
	@echo "make test-slow      only the slow tests"
	@echo "make test-<pkg>     one package alone in its own fresh venv: $(PACKAGES)"
	@echo "make lint           ruff"
	@echo "make bench          the benchmarks under bench/"
	@echo "make train          collect nsm-100 (resumable) and train the NSM model shipped in nsm-agent"
	@echo "make train-nsm50    collect nsm-50 (resumable) and train models/nsm-50 (the paper's 50-demo budget)"
	@echo "make train-baselines  collect vla-300 at 128x128 (resumable) and train the ACT baselines (BASELINE_MODES=e2e pg; resumable)"
	@echo "make eval-baselines   the trained baselines on move, hanoi3, hanoi4, 30 test-seed episodes each (resumable)"
	@echo "make reproduce      the full protocol (move to 5 blocks, 50 episodes, all installed agents) -> docs/RESULTS.md"

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python $(PYPROJECTS)
	$(BIN)/pip install --quiet ruff hatchling pytest-xdist
	$(BIN)/pip install --quiet $(foreach p,$(PACKAGES),-e "packages/$(p)[$(EXTRAS_$(p))]")
	# lerobot without its dependencies: see the `datasets` extra in packages/hanoi-env/pyproject.toml
	$(BIN)/pip install --quiet --no-deps "lerobot==0.4.4"
	# No torchcodec (see the `datasets` extra): LeRobot prefers it whenever it is importable,
	# and it needs system FFmpeg libraries. pip never removes what an older extra installed,
	# so a venv made before that change loses it here.
	if $(BIN)/pip show --quiet torchcodec 2>/dev/null; then $(BIN)/pip uninstall --quiet --yes torchcodec; fi
	# Nor opencv-python-headless (an older `datasets` extra listed it): both wheels write cv2/,
	# so removing one breaks the other until it is reinstalled.
	if $(BIN)/pip show --quiet opencv-python-headless 2>/dev/null; then \
	  cv=$$($(BIN)/pip show opencv-python | sed -n 's/^Version: //p') && \
	  $(BIN)/pip uninstall --quiet --yes opencv-python-headless && \
	  $(BIN)/pip install --quiet --force-reinstall --no-deps "opencv-python==$$cv"; fi
	touch $@

setup: $(VENV)/.installed

test: setup
	$(ENSURE_XDIST)
	$(BIN)/python -m pytest -m "not slow" -p no:cacheprovider $(XDIST) $(PYTEST_ARGS)

test-slow: setup
	$(ENSURE_XDIST)
	$(BIN)/python -m pytest -m slow -p no:cacheprovider $(XDIST) $(PYTEST_ARGS)

# One package installed alone (non-editable, as a user would) in a fresh venv of its own.
$(addprefix test-,$(PACKAGES)): test-%:
	rm -rf .venvs/$*
	$(PYTHON) -m venv .venvs/$*
	.venvs/$*/bin/pip install --quiet --upgrade pip
	$(if $(filter $*,$(NEEDS_TORCH)),.venvs/$*/bin/pip install --quiet $(TORCH_CPU),true)
	.venvs/$*/bin/pip install --quiet "packages/$*[$(ALONE_$*)]" pytest-xdist
	.venvs/$*/bin/python -m pytest -m "not slow" -p no:cacheprovider $(XDIST) $(TESTS_$*) $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check .

demo: setup
	$(BIN)/hanoi-bench demo --out outputs/demo

reproduce: setup
	$(BIN)/hanoi-bench reproduce --out docs/RESULTS.md --results docs/results

train: setup
	$(BIN)/hanoi-env collect --preset nsm-100 --out $(NSM_DATA) --resume
	$(BIN)/nsm-agent train --dataset $(NSM_DATA) --out $(NSM_MODEL) --overwrite

train-nsm50: setup
	$(BIN)/hanoi-env collect --preset nsm-50 --out $(NSM50_DATA) --resume
	$(BIN)/nsm-agent train --dataset $(NSM50_DATA) --out $(NSM50_MODEL) --overwrite

train-baselines: setup
	$(BIN)/hanoi-env collect --preset vla-300 --camera-size 128 --vcodec libsvtav1 --out $(BASELINE_DATA) --resume
	for mode in $(BASELINE_MODES); do
	  out=$(BASELINE_OUT)/act-$$mode
	  resume=$$([ -e $$out/train/checkpoints/last ] && echo --resume || true)
	  OMP_NUM_THREADS=2 $(BIN)/vla-agent finetune --dataset $(BASELINE_DATA) --mode $$mode --out $$out $$resume $(BASELINE_OPTS)
	done

# The baselines' Table II rows: the protocol's settings for them, on the test seeds, at the
# frame size they were trained on; two workers (each policy runs on one torch thread).
BASELINE_EVAL = --setting move,hanoi3,hanoi4 --seed-set test --episodes 30 --camera-size 128 --workers 2 \
	--resume --out docs/results
eval-baselines: setup
	for mode in $(BASELINE_MODES); do
	  $(BIN)/hanoi-bench run --agent vla-$$mode --agent-opt policy=$(BASELINE_OUT)/act-$$mode/policy \
	    --label act-$$mode $(BASELINE_EVAL)
	done

bench: setup
	for b in bench/[!_]*.py; do echo "== $$b"; $(BIN)/python $$b; done

clean:
	rm -rf $(VENV) .venvs build dist
