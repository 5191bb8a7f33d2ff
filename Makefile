# Set-up and the two entry points of the README: `make report` and `make test`.
SHELL := /bin/bash
PY    ?= python3
VENV  := .venv
BIN   := $(VENV)/bin

.PHONY: setup report test lint check bench stability clean

# Idempotent: a stamp file records a finished install; system packages only when missing.
setup: $(VENV)/.stamp

$(VENV)/.stamp: pyproject.toml scripts/setup_system.sh
	bash scripts/setup_system.sh
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

report: setup
	DRJIT_LIBLLVM_PATH=$$(bash scripts/find_llvm.sh) $(BIN)/ssct-harness report

test: setup
	DRJIT_LIBLLVM_PATH=$$(bash scripts/find_llvm.sh) $(BIN)/python -m pytest -q

# The house rules: ruff (lint + format), the stages' import contracts (pyproject.toml), no dead code.
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports
	$(BIN)/vulture harness ssct scenes scripts/vulture_whitelist.py --min-confidence 60

# CI gate: the house rules, then thresholds.toml + references/baselines (exit 1 on a regression);
# verdict in reports/check/.
check: setup lint
	DRJIT_LIBLLVM_PATH=$$(bash scripts/find_llvm.sh) $(BIN)/ssct-harness check --json reports/check/verdict.json

bench: setup
	DRJIT_LIBLLVM_PATH=$$(bash scripts/find_llvm.sh) $(BIN)/ssct-harness bench --out reports/bench

stability: setup
	DRJIT_LIBLLVM_PATH=$$(bash scripts/find_llvm.sh) $(BIN)/ssct-harness stability --out reports/stability

clean:
	rm -rf $(VENV) reports/*/ .pytest_cache

# docs/methods.md's knob tables, regenerated from the settings classes (harness/report/knob_docs.py).
.PHONY: docs
docs: setup
	$(BIN)/python -m harness.report.knob_docs --write
