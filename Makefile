# Set-up and checks for a fresh machine: `make demo` and `make test` create
# the virtual environment on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test bench clean

$(BIN)/coordfit: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

demo: $(BIN)/coordfit
	$(BIN)/coordfit demo

test: $(BIN)/coordfit
	$(BIN)/python -m pytest -q

bench: $(BIN)/coordfit
	$(BIN)/python -m pip install --quiet -e '.[test,bench]' || echo "open3d not installed: the matching benchmark runs without its peer"
	$(BIN)/python bench/bench_solvers.py
	$(BIN)/python bench/bench_matching.py
	$(BIN)/python bench/bench_report.py

clean:
	rm -rf $(VENV) build *.egg-info
