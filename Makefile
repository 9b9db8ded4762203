# robustgrasp — two commands set everything up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.docs-installed

.PHONY: demo test test-slow test-all bench lint docs clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,sim,sim-mesh,sweep,notebooks,mesh,meshdata]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/robustgrasp demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

# The slow physics, notebook and sweep tests (CI runs them in a cheap form via .ci/run).
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

lint: $(STAMP)
	$(BIN)/ruff check .

# The documentation site (Sphinx + MyST-NB) in docs/_build/html. Strict: any warning fails
# (broken links and cross-references, docstrings that do not parse). Notebooks are rendered from
# their stored outputs, not executed.
$(DOCS_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(BIN)/sphinx-build -b html -E -W --keep-going -n -q docs docs/_build/html
	@echo "docs built: docs/_build/html/index.html"

clean:
	rm -rf $(VENV) .pytest_cache build dist docs/_build
