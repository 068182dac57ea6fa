# Two commands do all set-up on a fresh machine:
#   make main   # collect -> train OneTwoVLA and flat -> evaluate (the main job)
#   make test   # the test suite
PYTHON ?= python
VENV ?= .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1
export TOKENIZERS_PARALLELISM ?= false

.PHONY: install test main lint bench

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-cache-dir --upgrade pip
	$(PY) -m pip install -q --no-cache-dir -e ".[dev]"
	touch $@

install: $(VENV)/.installed

test: install
	$(PY) -m pytest

main: install
	$(VENV)/bin/onetwovla-main

lint: install
	$(VENV)/bin/ruff check onetwovla tests benchmarks
	$(VENV)/bin/ruff format --check onetwovla tests benchmarks
