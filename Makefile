# Everything a fresh clone needs: Python >= 3.11, pip, make.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
RUFF_VERSION := 0.17.8

.PHONY: test demo bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/aimmcal run --out demo-output --json demo-output.json

bench: $(STAMP)
	$(BIN)/python bench/run_all.py --out docs/benchmarks.md

lint: $(STAMP)
	$(BIN)/python -m pip install --quiet 'ruff==$(RUFF_VERSION)'
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

clean:
	rm -rf $(VENV) demo-output demo-output.json .pytest_cache
