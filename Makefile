# Two commands set everything up on a fresh machine:
#   make test   creates .venv (CPU torch 2.13.0), installs manidp with its dev extras, runs the tests
#   make demo   runs the main job on its small default (manidp bench --preset demo) into runs/demo/
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test test-slow lint demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	# CPU build first, so that nothing later pulls a multi-GB CUDA build onto a CPU machine.
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

test: venv
	$(PY) -m pytest

test-slow: venv
	$(PY) -m pytest -m slow

lint: venv
	$(VENV)/bin/ruff check src tests benchmarks examples
	$(VENV)/bin/ruff format --check src tests benchmarks examples

# box lifting: demonstrations, profile, DP / ManiDP / GMM-GMR, lambda on validation seeds, test table;
# a second run reuses everything finished (the synthetic profile benchmark: manidp demo --profiles)
demo: venv
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1 MUJOCO_GL=egl $(PY) -m manidp demo

bench: venv
	$(PY) benchmarks/spd_ops.py
	$(PY) benchmarks/manipulability.py
	$(PY) benchmarks/guidance_latency.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/unet_speed.py
	$(PY) benchmarks/policy_speed.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
