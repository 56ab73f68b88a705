# tspvol: every command a developer or CI needs. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export PATH := $(CURDIR)/$(BIN):$(HOME)/.cargo/bin:$(PATH)
export VIRTUAL_ENV := $(CURDIR)/$(VENV)

.PHONY: help python-floor venv venv-test build demo test test-rust test-python fuzz bench clean

help: ## List the targets
	@grep -E '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*## "}; {printf "  %-12s %s\n", $$1, $$2}'

# pip without its chatter ("Requirement already satisfied", version notices), also when
# maturin runs it.
export PIP_QUIET := 1
export PIP_DISABLE_PIP_VERSION_CHECK := 1
# The requirements of the named groups of pyproject.toml ("runtime" = [project] dependencies,
# else an optional-dependencies extra), one a line.
REQUIREMENTS = $(BIN)/python -c "import sys, tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print('\n'.join(d for g in sys.argv[1:] for d in (p['dependencies'] if g == 'runtime' else p['optional-dependencies'][g])))"
# Exits with a message unless the interpreter meets requires-python (">=X.Y") of pyproject.toml.
PYTHON_FLOOR = -c "import re, sys, tomllib; floor = tomllib.load(open('pyproject.toml', 'rb'))['project']['requires-python']; need = tuple(int(n) for n in re.search(r'>=\s*([0-9.]+)', floor).group(1).split('.')); sys.exit(0 if sys.version_info[:len(need)] >= need else f'error: Python {sys.version.split()[0]} ({sys.executable}) is below requires-python {floor!r} of pyproject.toml')"

python-floor: ## Check that the virtualenv's Python (before there is one, PYTHON's) meets requires-python
	@$(if $(wildcard $(BIN)/python),$(BIN)/python,$(PYTHON)) $(PYTHON_FLOOR)

$(BIN)/python:
	@$(PYTHON) $(PYTHON_FLOOR) || { echo "error: $(PYTHON) cannot run the project (Python 3.11+ with tomllib)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

# Runtime dependencies only (what build and demo need).
$(VENV)/.deps: pyproject.toml | $(BIN)/python
	@command -v cargo >/dev/null || { echo "error: cargo (Rust) is needed: https://rustup.rs"; exit 1; }
	@echo "pip install maturin and the runtime dependencies of pyproject.toml"
	@$(REQUIREMENTS) runtime | xargs -d '\n' $(BIN)/python -m pip install "maturin>=1.5,<2"
	touch $@

# What the tests and the benchmarks add: pytest, the browser test, the readers' formats.
$(VENV)/.deps-test: pyproject.toml $(VENV)/.deps
	@echo "pip install the test and io extras of pyproject.toml"
	@$(REQUIREMENTS) test io | xargs -d '\n' $(BIN)/python -m pip install
	touch $@

venv: $(VENV)/.deps ## Create the virtualenv with the runtime dependencies

venv-test: $(VENV)/.deps-test ## Add the test dependencies (pytest, playwright, the readers' formats)

build: venv ## Build the extension (release) and install tspvol into the virtualenv
	$(BIN)/maturin develop --release --quiet

demo: build ## Run the main job on the built-in shock data set (frames, movie, report in out/demo)
	$(BIN)/tspvol demo --out out/demo
	@$(BIN)/python -c "from tspvol.demo import locations; print(locations('out/demo'))"

# The core's tests share target/ with the extension's release build, so its dependencies
# (zarrs among them) compile once.
test-rust: build ## Run the Rust core's tests
	cargo test --release -p tspvol-core -q

browser: ## Install Debian's chromium (for the browser test) if /usr/bin/chromium is missing
	@test -x /usr/bin/chromium || (apt-get update -qq && apt-get install -y -qq chromium)
.PHONY: browser

test-python: build venv-test browser ## Run the Python tests
	$(BIN)/python -m pytest -q tests

test: python-floor venv-test test-rust test-python ## Install, build and pass every test (Rust and Python)

# FUZZ_CASES cases per target, FUZZ_SECONDS at most per Rust target (proptest: metadata fields
# and bytes, chunks), then the store-corruption fuzzer of the Python tests with FUZZ_CASES cases.
FUZZ_CASES ?= 5000
FUZZ_SECONDS ?= 120
fuzz: build venv-test ## Fuzz the store for longer than the tests do (FUZZ_CASES, FUZZ_SECONDS)
	TSPVOL_FUZZ_CASES=$(FUZZ_CASES) TSPVOL_FUZZ_SECONDS=$(FUZZ_SECONDS) cargo test --release -p tspvol-core -q --test fuzz_store -- --nocapture --test-threads 1
	PROPTEST_CASES=$(FUZZ_CASES) cargo test --release -p tspvol-core -q --lib arbitrary_chunks
	TSPVOL_FUZZ_CASES=$(FUZZ_CASES) $(BIN)/python -m pytest -q -s tests/test_store_integrity.py -k damaged

bench: build venv-test ## Run the benchmarks and rewrite BENCHMARKS.md (with peers and simulation data when installed)
	$(BIN)/python benchmarks/run.py

bench-peers: venv-test ## Install the peer renderers the benchmarks compare with (VTK, yt; libOSMesa if missing) and FLIP
	$(BIN)/python -m pip install vtk yt flip-evaluator
	@ldconfig -p | grep -q libOSMesa || (apt-get update -qq && apt-get install -y -qq libosmesa6)

bench-data: venv ## Solve PyClaw's 3-D Euler shock-bubble once into benchmarks/data/ (used by make bench)
	@command -v gfortran >/dev/null || (apt-get update -qq && apt-get install -y -qq gfortran)
	@$(BIN)/python -m pip show clawpack >/dev/null 2>&1 || $(BIN)/python -m pip install clawpack
	$(BIN)/python benchmarks/simdata.py
.PHONY: bench-peers bench-data

# One wheel for every supported Python (abi3) and any Linux with glibc 2.17+ (manylinux2014),
# linked by zig (from PyPI) against that old glibc; its own target dir, as its linker differs.
wheel: venv ## Build the manylinux abi3 wheel into dist/ (installs without a Rust toolchain)
	$(BIN)/python -m pip install "ziglang>=0.11"
	rm -f dist/tspvol-*.whl
	CARGO_TARGET_DIR=target/wheel $(BIN)/maturin build --release --zig --compatibility manylinux2014 --out dist

# A fresh virtualenv with nothing on PATH but the system's (no cargo, no rustc), the wheel
# installed from dist/ with its dependencies, and one frame rendered by its tspvol command.
WHEEL_ENV := target/wheel-check
wheel-check: wheel ## Install the wheel into a fresh virtualenv without Rust and render a frame with it
	rm -rf $(WHEEL_ENV) && $(PYTHON) -m venv $(WHEEL_ENV)
	env -i HOME="$(HOME)" PATH=/usr/bin:/bin PIP_QUIET=1 PIP_DISABLE_PIP_VERSION_CHECK=1 $(WHEEL_ENV)/bin/python -m pip install dist/tspvol-*.whl
	@env -i PATH=/usr/bin:/bin sh -c '! command -v cargo >/dev/null && ! command -v rustc >/dev/null' || { echo "error: Rust is on the check's PATH"; exit 1; }
	cd $(WHEEL_ENV) && env -i HOME="$(HOME)" PATH=/usr/bin:/bin bin/tspvol render shock_wave:64x16x16x4 -o frame.png --mode mip
	@test -s $(WHEEL_ENV)/frame.png && echo "the wheel installs and renders without Rust: $(WHEEL_ENV)/frame.png"
.PHONY: wheel wheel-check

clean: ## Remove build products and the virtualenv
	rm -rf target $(VENV) out dist python/tspvol/*.so
