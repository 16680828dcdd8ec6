# Two entry points: `make demo` and `make test`. Both create .venv and install the pinned package.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs clean

# MuJoCo renders offscreen through EGL (Mesa's software rasteriser); set before mujoco is imported.
export MUJOCO_GL ?= egl

$(STAMP): pyproject.toml
	bash tools/install_system_deps.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/ncsm demo --out ncsm-demo

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/python -m pytest

docs: $(STAMP)
	$(BIN)/python tools/sync_docs.py

clean:
	rm -rf $(VENV) ncsm-demo .pytest_cache .hypothesis
