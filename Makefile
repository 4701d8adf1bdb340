# PAWS Studio. `make demo` runs the main job, `make test` the tests; both set everything up first.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-quick lint js bench repro active-eval report calibrate docs clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

demo: setup
	$(BIN)/paws demo

test: lint js
	$(BIN)/python -m pytest -q

test-quick: setup  # the inner loop: ruff, then the tests not marked slow (about two minutes)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not slow"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/mypy

# the web pages' checks: ESLint and the node --test unit tests (Node 20+; npm ci when the lock changes)
js: node_modules/.package-lock.json
	npx --no-install eslint web tests/web eslint.config.js
	node --test tests/web/

node_modules/.package-lock.json: package.json package-lock.json
	npm ci --no-audit --no-fund --prefer-offline

bench: setup
	$(BIN)/python bench/run_all.py

# The reproduction and the active-selection evaluation: days of compute on 2 cores, cut off they
# resume where they stopped (experiments/repro/plan.json names REPRO_DIR's datasets 1-3).
REPRO_DIR ?= paws-repro
ACTIVE_DIR ?= $(REPRO_DIR)-active
repro: setup
	PAWS_DATA_DIR=$(REPRO_DIR) $(BIN)/python -m experiments.repro --workers 2 --out experiments/repro

active-eval: setup
	PAWS_DATA_DIR=$(REPRO_DIR) $(BIN)/python -m experiments.active --datasets 1 2 --work $(ACTIVE_DIR) \
		--out experiments/active

# their tables, plots and the results pages' generated blocks rewritten from the results so far
# (safe while they run)
report: setup
	PAWS_DATA_DIR=$(REPRO_DIR) $(BIN)/python -m experiments.repro --workers 2 --out experiments/repro \
		--report-only --page docs/results/reproduction.md > /dev/null
	PAWS_DATA_DIR=$(REPRO_DIR) $(BIN)/python -m experiments.active --datasets 1 2 --work $(ACTIVE_DIR) \
		--out experiments/active --report-only --page docs/results/active-selection.md > /dev/null
	$(BIN)/python -m experiments.level_table --page docs/results/behaviour-levels.md > /dev/null

calibrate: setup
	$(BIN)/paws calibrate --write

docs: setup  # the docs site on http://127.0.0.1:8000, rebuilt as its pages change
	$(BIN)/mkdocs serve

clean:
	rm -rf $(VENV) paws-data .pytest_cache
