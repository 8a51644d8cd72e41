# idc: the two commands a fresh clone needs.
#   make demo   the whole pipeline on the small default profile, end to end
#   make test   the test suite (what CI runs)
# Both create the virtual environment .venv on first use.

PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
# The ETH/UCY files are fetched from here (a local directory or an http(s) URL base).
export IDC_DATA_SOURCE ?= $(abspath ../shared/data/eth_ucy)

.PHONY: demo test venv lint bench clean

venv: $(VENV)/.installed

# torch is pinned to the local CPU wheel first, so the range in pyproject.toml never pulls a CUDA build.
$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet torch==2.13.0 2>&1 | grep -v "^WARNING: Location" || true
	$(BIN)/pip install --quiet -e '.[dev]' 2>&1 | grep -v "^WARNING: Location" || true
	$(BIN)/python -c "import idc, torch, torchrl" && touch $@

demo: venv
	$(BIN)/idc sim

test: venv
	$(BIN)/pytest -q

lint: venv
	$(BIN)/ruff check idc tests bench

bench: venv
	$(BIN)/python bench/bench_sfm.py
	$(BIN)/python bench/bench_env.py

clean:
	rm -rf outputs mlflow.db mlartifacts .pytest_cache
