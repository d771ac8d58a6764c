# lipm_mpc_ros developer entry points.
#
#   make demo    start the nodes on a private ROS domain and walk a plan
#   make test    run the test suite on every core (pytest-xdist; creates .venv on first use)
#   make docs    build the manual (Sphinx, MyST pages in docs/) into out/docs/, warnings as errors
#   make colcon-check   build the package with colcon in a temporary workspace
#   make bench   the performance benchmarks (issue 5): table on stdout, JSON in out/bench.json
#
# ROS 2 Jazzy comes from PyPI wheels, which exist for CPython 3.12 only, so the
# venv must be made with a Python 3.12 interpreter.

SHELL := /bin/bash
.DEFAULT_GOAL := test

VENV        := .venv
VENV_PY     := $(VENV)/bin/python
ROS_PKGS    := 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces
PYTEST_ARGS ?=
# pytest-xdist workers of `make test` (0: one process). Whole files go to a worker (--dist loadfile), so a
# module's fixtures (a build, a simulated walk) run once; the serial tests run alone, and the files whose tests
# take seconds each are handed out first (--no-loadscope-reorder keeps test/conftest.py's order), so that both
# workers finish together. --durations=25: the log ends with the slowest tests, files and each worker's seconds.
PYTEST_WORKERS ?= 2
ROS_DOMAIN_ID ?= 42

# Keep DDS discovery on loopback for everything started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PIP_DISABLE_PIP_VERSION_CHECK := 1
export PIP_ROOT_USER_ACTION := ignore

# Prints the absolute path of a CPython 3.12: python3.12 on PATH if it runs
# (pyenv's shim refuses while the global version is another one), then pyenv's
# 3.12.1 through the shim, then pyenv's 3.12.1 directly.
define find_python312
for cand in "python3.12" \
            "env PYENV_VERSION=3.12.1 python3.12" \
            "$$(pyenv root 2>/dev/null || echo $$HOME/.pyenv)/versions/3.12.1/bin/python3.12"; do \
  if $$cand --version >/dev/null 2>&1; then \
    $$cand -c 'import sys; assert sys.version_info[:2] == (3, 12); print(sys.executable)' 2>/dev/null && exit 0; \
  fi; \
done; \
echo "error: no Python 3.12 found (tried python3.12, PYENV_VERSION=3.12.1 python3.12, pyenv's 3.12.1)" >&2; exit 1
endef

.PHONY: venv test docs demo colcon-check bench clean distclean

venv: $(VENV)/.installed

# The stamp is redone whenever setup.py changes (dependencies, entry points).
$(VENV)/.installed: setup.py
	@set -euo pipefail; \
	if ! $(VENV_PY) -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then \
	  if [ -e $(VENV_PY) ]; then \
	    echo "error: $(VENV) exists but is not a working Python 3.12 venv; run 'make distclean'" >&2; exit 1; \
	  fi; \
	  py=$$( $(find_python312) ); \
	  echo "creating $(VENV) with $$py"; \
	  "$$py" -m venv $(VENV); \
	fi; \
	$(VENV_PY) -m pip install -q uv || echo "warning: could not install uv, using pip" >&2; \
	if [ -x $(VENV)/bin/uv ] && $(VENV)/bin/uv pip install --compile-bytecode --python $(VENV_PY) $(ROS_PKGS) -e '.[test]'; then \
	  :; \
	else \
	  echo "uv failed or missing; installing with pip" >&2; \
	  $(VENV_PY) -m pip install $(ROS_PKGS) -e '.[test]'; \
	fi
	@touch $@

test: $(VENV)/.installed
	$(VENV_PY) -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=25 test $(PYTEST_ARGS)

# The parameter, topic and API reference are generated from the code at each build (docs/_ext/).
docs: $(VENV)/.installed
	$(VENV_PY) -m sphinx -W --keep-going -q -b html docs out/docs
	@echo "manual: out/docs/index.html"

# ROBOT=g1 (or talos): the humanoid body in MuJoCo walks through the nodes instead (humanoid_sim_node, lockstep):
# out/demo_walk.mcap with joint_states, out/demo_$(ROBOT).mp4 and the summary.
ROBOT ?=
demo: export ROS_DOMAIN_ID := $(ROS_DOMAIN_ID)
demo: $(VENV)/.installed
ifeq ($(ROBOT),)
	$(VENV_PY) -m lipm_mpc_ros.ros.demo
	@echo "G1 humanoid in MuJoCo (offline, closed loop): out/demo_g1.mp4, figures in out/demo_g1.json"
	MUJOCO_GL=egl $(VENV_PY) -m lipm_mpc_ros.cli.simulate --robot g1 --plan config/plans/g1/straight.yaml \
	    --video out/demo_g1.mp4 --json > out/demo_g1.json
else
	MUJOCO_GL=egl $(VENV_PY) -m lipm_mpc_ros.ros.demo --robot $(ROBOT)
endif

# Installs colcon + ament_package into a throwaway venv, copies the package into
# a temporary workspace, runs `colcon build` and checks the install tree.
colcon-check: $(VENV)/.installed
	$(VENV_PY) -m pytest -q test/test_colcon_build.py $(PYTEST_ARGS)

# Installs the peers (`.[bench]`: qpmpc, qpsolvers, cvxpy, ...) into the venv, then runs
# every benchmark of `bench` (scenarios S1-S3 against the peers, scaling in N, the
# nodes' real-time loop: about 10 minutes) on ROS domain $(ROS_DOMAIN_ID).
BENCH_ARGS ?=
bench: export ROS_DOMAIN_ID := $(ROS_DOMAIN_ID)
bench: $(VENV)/.installed
	@if [ -x $(VENV)/bin/uv ]; then $(VENV)/bin/uv pip install --python $(VENV_PY) -q -e '.[bench]'; \
	else $(VENV_PY) -m pip install -q -e '.[bench]'; fi
	@mkdir -p out
	$(VENV)/bin/bench --output out/bench.json $(BENCH_ARGS)

clean:
	rm -rf build install log out .pytest_cache .hypothesis *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
