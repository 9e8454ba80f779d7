# Two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PROBLEM ?= problems/default.yaml

.PHONY: setup setup-test demo lint test bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	PYTHON=$(PYTHON) bash scripts/setup.sh
	touch $@

setup-test: setup
	bash scripts/setup.sh --browser

demo: setup
	$(BIN)/paintopt fk
	$(BIN)/paintopt workspace $(PROBLEM)
	$(BIN)/paintopt solve $(PROBLEM)

# ruff and mypy read their settings from pyproject.toml
lint: setup
	$(BIN)/ruff check paintopt tests benchmarks
	$(BIN)/mypy

test: setup-test lint
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/paintopt bench

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
