# csc: every target sets itself up on a fresh machine (it creates .venv first).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SRC    := csc tests bench

.PHONY: setup test lint bench demo figures fuzz clean

setup: $(STAMP)

# torch is pinned to the CPU build by constraints.txt; users with a GPU install their own
# torch into .venv first and then run `make setup`.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check $(SRC)
	$(BIN)/ruff format --check $(SRC)
	$(BIN)/mypy

bench: setup
	$(BIN)/python -m bench.reader

demo: setup
	@echo "make demo: not built yet (it needs csc synth, extract, profile and replay)"

figures: setup
	@echo "make figures: not built yet (it needs csc profile and replay)"

clean:
	rm -rf $(VENV) .bench .pytest_cache .mypy_cache .ruff_cache
