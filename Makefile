# PAWS Studio. `make demo` runs the main job, `make test` the tests; both set everything up first.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-quick lint js bench repro table1 table1-methods fig3c fig3a table2 active-eval report calibrate docs clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh

demo: setup
	$(BIN)/paws demo

# The storage and server tests run with MuJoCo, MetaWorld, gymnasium and torch unimportable
# (PAWS_TEST_NO_SIM=1; their data is committed: tests/fixtures/small_data.py), then theirs that
# need the simulator (marked `sim` or `render`) with it, as does everything else: each test once.
test: lint js
	$(BIN)/python -m pytest -q --ignore=tests/storage --ignore=tests/server
	PAWS_TEST_NO_SIM=1 $(BIN)/python -m pytest -q tests/storage tests/server
	$(BIN)/python -m pytest -q -m "sim or render" tests/storage tests/server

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
# The reproductions train in fp32 on every machine (PAWS_CPU_BF16=0; runs in bf16 pair only with runs in
# bf16): REPRO_BF16=auto lets a CPU with native bf16 use it.
REPRO_BF16 ?= 0
ACTIVE_DIR ?= $(REPRO_DIR)-active
repro: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(REPRO_DIR) $(BIN)/python -m experiments.repro --workers 2 --out experiments/repro

# Table 1 over the paper's ten MetaWorld tasks: every algorithm at the package's defaults (PAWS:
# Eq. 3 on every preference), 3 seeds, 500 preferences and PAWS at 50; its own data folder and results
# (experiments/table1). TABLE1_TASKS=... runs fewer (tasks added later join the same plan).
TABLE1_DIR ?= paws-table1
TABLE1_TASKS ?= button-press-v3 door-open-v3 drawer-open-v3 faucet-close-v3 lever-pull-v3 peg-insert-side-v3 \
	plate-slide-v3 push-back-v3 sweep-into-v3 window-close-v3
TABLE1_ARGS = --package-defaults --tasks $(TABLE1_TASKS) --algos paws paws-state bc cpl piql --seeds 0 1 2 \
	--teachers --few-label-algos paws bc --ablation-task '' --workers 2 --out experiments/table1
table1: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro $(TABLE1_ARGS)

# Table 1's other methods (CPL+KL, Preference Transformer, DPPO, PAWS-Transformer) and Table 3's fourth
# cell (PAWS-state-Transformer) on the first three tasks, a view of Table 1's own plan: the same data, and
# its five methods' finished runs, found there and not run again (one start at a time per plan; page
# block methods-results).
METHODS_TASKS ?= door-open-v3 drawer-open-v3 sweep-into-v3
METHODS_ARGS = --package-defaults --tasks $(METHODS_TASKS) --algos paws paws-transformer paws-state \
	paws-state-transformer bc cpl cpl-kl piql pt dppo --seeds 0 1 2 --teachers --few-label-algos --ablation-task '' --workers 2 --out experiments/table1 \
	--view methods
table1-methods: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro $(METHODS_ARGS)

# Fig. 3c: PAWS's target n_eff swept at 50 preferences on lever-pull (3 seeds), a view of Table 1's plan.
FIG3C_ARGS = --package-defaults --tasks lever-pull-v3 --algos --few-label-algos paws --seeds 0 1 2 --teachers \
	--ablation-task lever-pull-v3 --ablation-pairs 50 --workers 2 --out experiments/table1 --view fig3c
fig3c: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro $(FIG3C_ARGS)

# Fig. 3a: segments of 64, 32, 16 and 8 steps with the same states, PAWS against PAWS-state on
# door-open, 3 seeds; one reproduction a length (experiments/fig3a/L<L>), its own data folder.
FIG3A_DIR ?= paws-fig3a
fig3a: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(FIG3A_DIR) $(BIN)/python -m experiments.fig3a --workers 2 --out experiments/fig3a

# Table 2 over the paper's three locomotion tasks, returns: every algorithm at the package's defaults but
# PAWS's target n_eff, the paper's 0.3 on locomotion, 3 seeds, 500 preferences; its own data folder and
# results (experiments/table2). TABLE2_TASKS=... runs fewer tasks (added ones join the same plan later).
TABLE2_DIR ?= paws-table2
TABLE2_TASKS ?= HalfCheetah-v5 Hopper-v5 Walker2d-v5
TABLE2_ARGS = --package-defaults --tasks $(TABLE2_TASKS) --algos paws paws-state bc cpl piql --seeds 0 1 2 \
	--algo-option 'paws={"target_neff": 0.3}' --algo-option 'paws-state={"target_neff": 0.3}' \
	--teachers --few-label-algos --ablation-task '' --workers 2 --out experiments/table2
table2: setup
	PAWS_CPU_BF16=$(REPRO_BF16) PAWS_DATA_DIR=$(TABLE2_DIR) $(BIN)/python -m experiments.repro $(TABLE2_ARGS)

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
	if [ -f experiments/table1/results.json ]; then PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro \
		$(TABLE1_ARGS) --report-only --page docs/results/ten-tasks.md > /dev/null; fi
	if [ -f experiments/table1/results.json ]; then PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro \
		$(METHODS_ARGS) --report-only --page docs/results/ten-tasks.md > /dev/null; fi
	if [ -f experiments/table1/results.json ]; then PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.repro \
		$(FIG3C_ARGS) --report-only --page docs/results/ten-tasks.md > /dev/null; fi
	if [ -d experiments/fig3a ]; then $(BIN)/python -m experiments.fig3a --out experiments/fig3a --report-only \
		--page docs/results/ten-tasks.md > /dev/null; fi
	if [ -f experiments/table1/results.json ]; then PAWS_DATA_DIR=$(TABLE1_DIR) $(BIN)/python -m experiments.credit \
		--results experiments/table1/results.json --out experiments/table1 --page docs/results/ten-tasks.md > /dev/null; fi
	if [ -f experiments/table2/results.json ]; then PAWS_DATA_DIR=$(TABLE2_DIR) $(BIN)/python -m experiments.repro \
		$(TABLE2_ARGS) --report-only --page docs/results/locomotion.md > /dev/null; fi
	if [ -f experiments/table2/results.json ]; then PAWS_DATA_DIR=$(TABLE2_DIR) $(BIN)/python -m experiments.credit \
		--results experiments/table2/results.json --out experiments/table2 --page docs/results/locomotion.md > /dev/null; fi

calibrate: setup
	$(BIN)/paws calibrate --write

docs: setup  # the docs site on http://127.0.0.1:8000, rebuilt as its pages change
	$(BIN)/mkdocs serve

clean:
	rm -rf $(VENV) paws-data .pytest_cache
