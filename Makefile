# One command each, on a fresh machine: `make demo` (set up + run the paper's scenario),
# `make test` (set up + run the tests). Everything installs into .venv in this folder.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NB_STAMP := $(VENV)/.notebooks

.PHONY: setup browser demo test lint bench mutation notebooks clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/constrained-control inspect robots/two_link/paper.toml
	$(BIN)/constrained-control simulate robots/two_link/paper.toml --out runs/paper

# The notebooks in JupyterLab: installs the package's "notebooks" extra (jupyterlab) into .venv
# on first use (running them as tests, `make test`, does not need it), then opens them.
notebooks: $(NB_STAMP)
	$(BIN)/jupyter lab notebooks/ $(if $(filter 0,$(shell id -u)),--allow-root)

$(NB_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,notebooks]'
	touch $(NB_STAMP)

# The browser test renders replay.html in Debian's Chromium (driven by playwright, which
# downloads no browser of its own).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	  else \
	    echo "the browser test needs Debian chromium: sudo apt-get install chromium" >&2; exit 1; \
	  fi; }

test: setup browser
	$(BIN)/python -m pytest

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: setup
	$(BIN)/python benchmarks/bench_dynamics.py
	$(BIN)/python benchmarks/bench_control.py
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_sweep.py

# Deliberate mistakes (a surface row's sign, its curvature, T2, Ṫ2, C2*, τ22 ...) that the
# physics tests must catch; see tests/mutation/run.py.
mutation: setup
	$(BIN)/python tests/mutation/run.py

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
