# balancebot — two commands do all set-up on a fresh machine: `make demo` and `make test`.
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PYTHON ?= python3.11
VENV := .venv
STAMP_VENV := $(VENV)/.installed
STAMP_BUILD := install/.built
# Files whose change needs a colcon rebuild (entry points, data files); Python sources are symlinked.
BUILD_INPUTS := $(wildcard src/*/setup.py src/*/setup.cfg src/*/package.xml src/*/config/*.yaml \
                 src/*/launch/*.launch.py src/*/web/*.html src/*/*/scenarios/*.yaml)
ENV := source tools/ros_env.sh &&

CONTROLLER ?= mjaya-dflc
MODE ?= lockstep
POPULATION ?= 4
ITERATIONS ?= 3

.PHONY: setup test test-fast lint demo bench firmware hil tune-service clean apt

setup: $(STAMP_BUILD)

$(STAMP_VENV): requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt 2>&1 \
	    | { grep -v "is ignored: it is neither" || true; }
	touch $@

$(STAMP_BUILD): $(STAMP_VENV) $(BUILD_INPUTS)
	$(ENV) flock /tmp/balancebot-colcon.lock colcon --log-base log build --symlink-install --build-base build --install-base install \
	    --event-handlers console_direct- >/dev/null
	touch $@

lint: setup
	$(ENV) ruff check src test bench tools

test: setup lint
	$(ENV) python -m pytest -q -p no:cacheprovider src test

test-fast: setup
	$(ENV) python -m pytest -q -p no:cacheprovider -m "not slow" src test

demo: setup
	$(ENV) python -m balancebot_bringup.demo --controller $(CONTROLLER) --scenarios $(or $(SCENARIO),case1 case2) \
	    --mode $(MODE) --out results/demo

firmware: setup
	$(ENV) bash src/balancebot_bridge/firmware/build.sh

hil: setup
	$(ENV) python -m balancebot_bringup.hil --scenario $(or $(SCENARIO),case1) \
	    $(if $(HIL_MODE),--mode $(HIL_MODE)) $(if $(RT),--rt-priority $(RT))

tune-service: setup
	$(ENV) python -m balancebot_bringup.tune_service --population $(POPULATION) \
	    --iterations $(ITERATIONS)

# `make bench` runs every bench in a quick mode (about a minute each here; ratios are taken
# within one run, so they hold on a loaded machine); `make bench FULL=1` runs the full settings.
BENCH_QUICK_controllers := --steps 500 --repeat 2
BENCH_QUICK_episodes := --quick
BENCH_QUICK_graph := --duration 2
BENCH_QUICK_optimizers := --quick
BENCH_QUICK_tuner_graph := --population 4 --iterations 2 --calls 30

bench: setup
	$(ENV) $(foreach b,$(basename $(notdir $(wildcard bench/*.py))),\
	    echo "== bench/$(b).py $(if $(FULL),,$(BENCH_QUICK_$(b)))" && \
	    python bench/$(b).py $(if $(FULL),,$(BENCH_QUICK_$(b))) &&) true

clean:
	rm -rf build install log $(VENV)
