# PAWS Studio. `make demo` runs the main job, `make test` the tests; both set everything up first.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-quick lint bench calibrate clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

demo: setup
	$(BIN)/paws demo

test: lint
	$(BIN)/python -m pytest -q

test-quick: setup  # the inner loop: lint, then the tests not marked slow (under a minute)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not slow"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: setup
	$(BIN)/python bench/run_all.py

calibrate: setup
	$(BIN)/paws calibrate --write

clean:
	rm -rf $(VENV) paws-data .pytest_cache
