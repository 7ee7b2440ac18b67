# Set-up and checks for a fresh machine: `make demo` and `make test` create
# the virtual environment on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: help demo test test-slow lint bench mutants planted quantiles clean

help:
	@echo "make demo   set up .venv, write out/example.xlsx and its report, print the summary"
	@echo "make test   set up .venv with the test extras and run the test suite"
	@echo "make test-slow  the slow tests: kill -9, signals, dask, fuzzing, wheel, LibreOffice"
	@echo "make lint   ruff and mypy over the tree (rules in pyproject.toml)"
	@echo "make bench  the benchmarks, each goal with its ratio and PASS/FAIL"
	@echo "make mutants  mutation testing (mutmut) of the statistics, site, matching and verdicts; writes mutation/REPORT.md"
	@echo "make planted  the feared bugs of mutation/planted.toml, planted one at a time: each must fail a test"
	@echo "make quantiles  rebuild engine/data/quantiles.npz (the critical values at the default levels) with the installed scipy"
	@echo "make clean  remove .venv and build files"

$(BIN)/coordfit: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

demo: $(BIN)/coordfit
	$(BIN)/coordfit demo

test: $(BIN)/coordfit
	$(BIN)/python -m pytest -q -rs -n auto -m "not slow"

test-slow: $(BIN)/coordfit
	$(BIN)/python -m pytest -q -rs -n auto -m slow

# mypy reads the packages under their installed names: build/typecheck/coordfit links
# to the source folders as setup.py maps them
TYPECHECK := build/typecheck

lint: $(BIN)/coordfit
	$(BIN)/python -m pip install --quiet -e '.[lint]'
	$(BIN)/ruff check .
	rm -rf $(TYPECHECK)/coordfit && mkdir -p $(TYPECHECK)/coordfit
	for part in engine excel_addin examples coordfit/__init__.py coordfit/__main__.py; do \
	  ln -s "$(CURDIR)/$$part" $(TYPECHECK)/coordfit/$$(basename $$part); done
	cd $(TYPECHECK) && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p coordfit

bench: $(BIN)/coordfit
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python -m pip install --quiet -e '.[bench-open3d]' || echo "open3d not installed: the matching benchmark runs without its peer"
	$(BIN)/python bench/bench_solvers.py
	$(BIN)/python bench/bench_matching.py
	$(BIN)/python bench/bench_names.py
	$(BIN)/python bench/bench_report.py
	$(BIN)/python bench/bench_batch.py
	$(BIN)/python bench/bench_udfs.py
	$(BIN)/python bench/bench_trimble.py
	$(BIN)/python bench/bench_site.py

# not part of `make test`: a whole run takes hours on two cores; a second run only
# tests the mutants of functions that changed
mutants: $(BIN)/coordfit
	$(BIN)/python -m pip install --quiet -e '.[test,mutation]'
	$(BIN)/python mutation/run_mutants.py

planted: $(BIN)/coordfit
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python mutation/run_mutants.py --planted

clean:
	rm -rf $(VENV) build *.egg-info

quantiles: $(BIN)/coordfit
	$(BIN)/python -c "from coordfit.engine.quantiles import write_table; write_table()"
