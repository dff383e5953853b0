# softobs: every target that needs the virtualenv creates it first.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
SOFTOBS := $(BIN)/softobs
STAMP   := $(VENV)/.installed

.PHONY: install test lint bench data reproduce demo clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/pytest -q

lint: $(STAMP)
	$(BIN)/ruff check softobs tests benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_model.py

clean:
	rm -rf build .pytest_cache .ruff_cache
