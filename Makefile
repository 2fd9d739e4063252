# Quick start: `make demo` and `make test`; each builds .venv from scratch when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= demo-output

.PHONY: demo test test-cli test-all bench lint clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/shearseg reproduce --out $(OUT)

# --durations: CI shows its slowest tests, so the suite stays within a few minutes on 2 cores.
# -n: pytest-xdist processes (CI has 2 cores); --dist loadfile keeps each file on one process, so
# a module-scoped fixture (a 250-frame detection, a rendered movie) is built once, not per worker.
# Numba's on-disk cache (cache=True, __pycache__ beside the source) is shared by the workers.
TEST_WORKERS ?= 2
PYTEST_N := -n $(TEST_WORKERS) --dist loadfile

test: $(STAMP)
	$(BIN)/python -m pytest -q --durations=15 $(PYTEST_N)

# the command-line tests alone (the real entry point on bad input, solve, error mapping)
test-cli: $(STAMP)
	$(BIN)/python -m pytest -q tests/test_cli.py tests/test_cli_bad_input.py

test-all: $(STAMP)
	$(BIN)/python -m pytest -q --runslow $(PYTEST_N)

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

lint: $(STAMP)
	$(BIN)/python -m pip install --quiet '.[dev]'
	$(BIN)/python -m ruff check src tests benchmarks examples
	$(BIN)/python -m mypy src/shearseg

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache build src/*.egg-info
