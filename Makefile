# The README's two commands: `make demo` and `make test`. Both work on a fresh clone.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
# torch first, pinned: this exact CPU build lies on the machine's disk; any other version
# pulls a multi-GB CUDA build.
TORCH  := torch==2.13.0

.PHONY: demo test lint type unit bench clean system-deps

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet $(TORCH)
	$(PIP) install --quiet -e .
	touch $@

$(VENV)/.installed-dev: $(VENV)/.installed
	$(PIP) install --quiet -e '.[dev]'
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/shared-autonomy study --workers 2

lint: $(VENV)/.installed-dev
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench

type: $(VENV)/.installed-dev
	$(VENV)/bin/mypy

system-deps:
	bash scripts/system-deps.sh

unit: $(VENV)/.installed-dev system-deps
	$(VENV)/bin/pytest -n 2

test: lint type unit

bench: $(VENV)/.installed-dev
	for b in bench/*.py; do $(PY) $$b --quick || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
