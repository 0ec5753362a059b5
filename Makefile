# The README's commands. Each creates .venv when it is missing and installs the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
SIZE ?= 3
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test test-slow bench docs install install-test install-docs release-check clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"

install-docs: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[docs]"

demo: install
	$(BIN)/valuewalk gridworld --size $(SIZE) --out out

# --dist loadgroup: tests go to whichever worker is free, but a module with module fixtures (the
# reference posteriors) marks itself as one xdist_group, so they are computed once, in one worker
# the docs build with warnings as errors; the examples they show run in the test suite.
# --durations=20: the slowest tests of every run (the suite's budget: tests/conftest.py)
test: install-test
	$(BIN)/ruff check src tests benchmarks experiments examples
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=20
	$(BIN)/sphinx-build -q -W --keep-going -b html docs docs/_build/html

docs: install-docs
	$(BIN)/sphinx-build -q -W --keep-going -b html docs docs/_build/html
	@echo "open docs/_build/html/index.html"

test-slow: install-test
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m slow

bench: install
	$(BIN)/python benchmarks/speed.py
	$(BIN)/python benchmarks/table1.py
	$(BIN)/python benchmarks/continuous_speed.py
	$(BIN)/python benchmarks/dynamics_speed.py
	$(BIN)/python benchmarks/determinant.py
	$(BIN)/python benchmarks/continuous_samplers.py
	$(BIN)/python benchmarks/gp_prior.py
	$(BIN)/python benchmarks/diagnostics_speed.py
	$(BIN)/python benchmarks/scaling.py  # resumable: rows in scaling.json are kept, not rerun
	$(BIN)/python benchmarks/importance_successors.py
	$(BIN)/python benchmarks/continuous_curvature.py
	$(BIN)/python benchmarks/continuous_models.py  # resumable: rows in continuous_models.json
	$(BIN)/python benchmarks/active.py  # resumable: rows in active.json; about 3 h in all

# what a user installs: the wheel and sdist build and pass twine check, and the wheel, installed
# alone into a fresh environment, runs the gridworld there (called by .ci/run)
RELEASE := build/release
release-check: install-test
	rm -rf $(RELEASE) && mkdir -p $(RELEASE)
	$(BIN)/python -m build --outdir $(RELEASE)/dist . > $(RELEASE)/build.log
	$(BIN)/twine check --strict $(RELEASE)/dist/*
	$(PYTHON) -m venv $(RELEASE)/venv
	$(RELEASE)/venv/bin/python -m pip install --quiet $(RELEASE)/dist/*.whl
	cd $(RELEASE) && venv/bin/valuewalk --version && \
		venv/bin/valuewalk gridworld --size 3 --out gridworld --no-progress > gridworld.log
	test -s $(RELEASE)/gridworld/gridworld3_posterior.nc
	@echo "release check passed: $$(ls $(RELEASE)/dist)"

clean:
	rm -rf $(VENV) out docs/_build build
