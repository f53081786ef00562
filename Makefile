# The two quick-start commands: `make demo` (main job) and `make test`.
# Both create the virtual environment and install what they need on first use,
# then compile the numba kernels (`mavguide compile`), so the first landing loads them.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plot]'
	$(BIN)/mavguide compile
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/mavguide demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python tools/bench_plan.py

clean:
	rm -rf $(VENV) build *.egg-info
