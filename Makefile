# The README's two commands: `make demo` (the main job) and `make test`.
# Both set up everything on a fresh machine first: Debian packages, a virtual environment, the package.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: setup system-deps demo test bench clean

system-deps:
	@bash scripts/system_deps.sh

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(STAMP)

setup: system-deps $(STAMP)

demo: setup
	$(BIN)/neural-assembler demo

# pytest's exit code 5 means it collected no tests: a broken suite (a bad path, an import error in a
# conftest, a wrong testpaths), never a success.
test: setup
	@set +e; $(BIN)/python -m pytest $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: FAILED: pytest collected no tests (exit 5): the suite is broken" >&2; fi; \
	exit $$rc

bench: setup
	$(BIN)/python -m pytest tests/benchmarks --benchmark-enable --benchmark-only

clean:
	rm -rf $(VENV) build *.egg-info
