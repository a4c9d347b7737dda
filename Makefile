# The two commands of the README: `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
DEMO_OUT ?= runs/demo
# The paper's experiment at a small scale that finishes in a few minutes on 2 cores.
DEMO_ARGS ?= --seeds 8 --trials 300 --chunk-steps 5000 --eval-steps 1000

.PHONY: demo dcs-demo test lint tables clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/python -m experiments.avoidance $(DEMO_ARGS) --out $(DEMO_OUT) --overwrite

# The DCS library on probe problems (supervised fit, learning-rate batch, topology).
dcs-demo: $(VENV)/.installed
	$(BIN)/python -m experiments.dcs_demo --out runs/dcs-demo --overwrite

# A larger stack for XLA's compiler (a deep compile once segfaulted on the default 8 MB).
# Two pytest workers (pytest-xdist), each test file on one worker so that its module
# fixtures are built once: most tests are bound by XLA's single-threaded compiler, so two
# workers use both cores of the CI machine (TEST_WORKERS=0: one process). The files run
# longest first (tests/conftest.py, SLOW_FIRST), not in pytest-xdist's order (most tests first).
TEST_WORKERS ?= 2
test: $(VENV)/.installed-test
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .
	ulimit -s unlimited 2>/dev/null || ulimit -s 65536 2>/dev/null || true; \
	$(BIN)/python -m pytest -q --durations=15 -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

# The docs' tables generated from the archive results/ (experiments.report.archive): rewrite
# the blocks that differ from their records (the test suite checks them).
tables: $(VENV)/.installed
	$(BIN)/python -m experiments.report.archive --write

lint: $(VENV)/.installed-test
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
