# idc: the two commands a fresh clone needs.
#   make demo   the whole pipeline end to end (fetch, GOED, IRL, 3 RL variants, eval) on a small profile,
#               then `make shipped`: the shipped models' results table (about a minute)
#   make test   the test suite (what CI runs)
# Both create the virtual environment .venv on first use.
# PROFILE=quick (~2 min) | default (tens of minutes) | paper (the paper's budgets, hours). By default the
# profile of params.yaml (quick), the one the committed dvc.lock was made with: after `make demo`,
# `dvc status` says the pipeline is up to date.

PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
# The ETH/UCY files are fetched from here (a local directory or an http(s) URL base).
export IDC_DATA_SOURCE ?= $(abspath ../shared/data/eth_ucy)

LOCK_PROFILE := $(shell sed -n 's/^profile: *//p' params.yaml)
PROFILE ?= $(LOCK_PROFILE)
IDC    := $(BIN)/idc

.PHONY: demo pipeline shipped test venv lint bench clean

venv: $(VENV)/.installed

# torch is pinned to the local CPU wheel first, so the range in pyproject.toml never pulls a CUDA build.
$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet torch==2.13.0 2>&1 | grep -v "^WARNING: Location" || true
	$(BIN)/pip install --quiet -e '.[dev,ray]' 2>&1 | grep -v "^WARNING: Location" || true
	$(BIN)/python -c "import idc, torch, torchrl" && touch $@

demo: pipeline

# The stages of dvc.yaml, always all of them, under one MLflow parent run (docs/PIPELINE.md); `dvc repro`
# runs the same commands and skips what is up to date.
# On the profile of params.yaml the outputs are byte-identical to those dvc.lock records: `dvc commit` then only
# copies goed.parquet, reward.pt and the policies into DVC's cache (without it, `dvc status` says "not in
# cache"). It changes nothing and fails if any output or dependency differs from the lock (code or config
# changed since the lock was committed); the note below says so and `dvc status` lists what.
pipeline: venv
	$(IDC) pipeline profile=$(PROFILE)
	@echo; echo "=== Policies trained by this run (profile=$(PROFILE), outputs/eval/table.md)."
	@echo "=== At profile=quick the learned ones train for seconds: expect ~0 % completion from them."
	@echo; cat outputs/eval/table.md
	@if [ "$(PROFILE)" = "$(LOCK_PROFILE)" ] && [ -x $(BIN)/dvc ]; then \
	  $(BIN)/dvc commit < /dev/null || echo "note: the outputs differ from dvc.lock; \`dvc status\` lists them"; fi
	$(shipped_table)

# The shipped models (models/MANIFEST.json) on SHIPPED_REPEATS paired episodes per policy and scene. Its own
# output folder, outside DVC's outputs: paths.outputs=outputs/shipped holds no trained policy, so `idc eval`
# falls back to the shipped copies in models/ (idc/shipped.py, one notice line each).
SHIPPED_REPEATS ?= 10
define shipped_table
	$(IDC) eval paths.outputs=outputs/shipped --repeats $(SHIPPED_REPEATS) --policies idc_sran,idc,adm_rl \
	  --workers 0 eval.figures=false eval.gif=false
	@echo; echo "=== Shipped models (models/MANIFEST.json, trained at profile=paper; outputs/shipped/eval/table.md)."
	@echo "=== $(SHIPPED_REPEATS) episodes per policy and scene; README.md has the 100-episode table."
	@echo; cat outputs/shipped/eval/table.md
endef

shipped: venv
	$(shipped_table)

# pytest-xdist: one worker per core (at most 4), a test file's tests on one worker (module fixtures run once)
test: venv
	$(BIN)/pytest -q -n auto --maxprocesses=4 --dist loadfile

lint: venv
	$(BIN)/ruff check idc tests bench

bench: venv
	$(BIN)/python bench/bench_sfm.py
	$(BIN)/python bench/bench_env.py
	$(BIN)/python bench/bench_rl.py
	$(BIN)/python bench/bench_eval.py

clean:
	rm -rf outputs mlflow.db mlartifacts .pytest_cache
