# Two entry points: `make demo` and `make test`. Both create .venv and install the pinned package.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs clean

$(STAMP): pyproject.toml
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
