# PAWS Studio. `make demo` runs the main job, `make test` the tests; both set everything up first.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test bench calibrate clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

demo: setup
	$(BIN)/paws demo

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python bench/bench_generation.py

calibrate: setup
	$(BIN)/paws calibrate --write

clean:
	rm -rf $(VENV) paws-data .pytest_cache
