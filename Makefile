# Two commands set everything up on a fresh machine:
#   make test   creates .venv (CPU torch 2.13.0), installs manidp with its dev extras, runs the tests
#   make demo   runs the main job on a small default and writes runs/demo/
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

demo: venv
	$(VENV)/bin/manidp demo --out runs/demo

bench: venv
	$(PY) benchmarks/spd_ops.py
	$(PY) benchmarks/manipulability.py
	$(PY) benchmarks/guidance_latency.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/unet_speed.py
	$(PY) benchmarks/policy_speed.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
