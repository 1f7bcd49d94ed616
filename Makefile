# csc: every target sets itself up on a fresh machine (it creates .venv first).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SRC    := csc tests bench
# The CPU torch pin. With your own (CUDA) torch already in .venv: make setup CONSTRAINTS=
CONSTRAINTS ?= -c constraints.txt

.PHONY: setup test lint bench demo figures fuzz clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt csc/assets.py
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q $(CONSTRAINTS) -e '.[dev]'
	$(BIN)/python -m csc.assets
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check $(SRC)
	$(BIN)/ruff format --check $(SRC)
	$(BIN)/mypy

bench: setup
	$(BIN)/python -m bench

demo: setup
	@echo "make demo: not built yet (it needs csc synth, extract, profile and replay)"

figures: setup
	@echo "make figures: not built yet (it needs csc profile and replay)"

clean:
	rm -rf $(VENV) .bench .pytest_cache .mypy_cache .ruff_cache
