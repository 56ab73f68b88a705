# tspvol: every command a developer or CI needs. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# cargo tests get their own target dir so they do not rebuild pyo3 for the extension each time
RUST_TEST_TARGET := target/rust-tests
export PATH := $(CURDIR)/$(BIN):$(HOME)/.cargo/bin:$(PATH)
export VIRTUAL_ENV := $(CURDIR)/$(VENV)

.PHONY: help venv build demo test test-rust test-python bench clean

help: ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-12s %s\n", $$1, $$2}'

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.deps: pyproject.toml | $(BIN)/python
	@command -v cargo >/dev/null || { echo "error: cargo (Rust) is needed: https://rustup.rs"; exit 1; }
	$(BIN)/python -m pip install --quiet "maturin>=1.5,<2" $$($(BIN)/python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print(' '.join(repr(d) for d in p['dependencies'] + p['optional-dependencies']['test'] + p['optional-dependencies']['io']))" | tr -d "'")
	touch $@

venv: $(VENV)/.deps ## Create the virtualenv with every dependency

build: venv ## Build the extension (release) and install tspvol into the virtualenv
	$(BIN)/maturin develop --release --quiet

demo: build ## Run the main job on the built-in shock data set (frames, movie, report in out/demo)
	$(BIN)/tspvol demo --out out/demo

test-rust: ## Run the Rust core's tests
	CARGO_TARGET_DIR=$(RUST_TEST_TARGET) cargo test --release -p tspvol-core -q

test-python: build ## Run the Python tests
	$(BIN)/python -m pytest -q tests

test: venv test-rust test-python ## Install, build and pass every test (Rust and Python)

bench: build ## Run the benchmarks and rewrite BENCHMARKS.md
	$(BIN)/python benchmarks/run.py

clean: ## Remove build products and the virtualenv
	rm -rf target $(VENV) out python/tspvol/*.so
