# Two commands do all the set-up on a fresh machine:
#   make demo   - venv + install + one closed-loop simulation of a built-in scenario (metrics, PNG, report page in out/demo)
#   make test   - venv + install (with the LLM and test extras) + ruff (lint, import order) + the whole test suite
#   make test-fast - the same without the closed-loop tests marked `slow`
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# This machine's CPU build of torch lies on disk; bring your own elsewhere (e.g. TORCH_SPEC=torch).
TORCH_SPEC ?= torch==2.13.0
PYTEST_ARGS ?= -n 2

.PHONY: venv install install-dev demo lint test test-fast bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

venv: $(PY)

install: venv
	$(PY) -c "import torch" 2>/dev/null || $(PIP) install -q "$(TORCH_SPEC)"
	$(PIP) install -q -e ".[llm]"

install-dev: install
	$(PIP) install -q -e ".[llm,real,test]"

demo: install
	$(VENV)/bin/align2act demo --out out/demo

lint: install-dev
	$(VENV)/bin/ruff check .

# pytest exits 5 when it collects no test; that is not a failure of the build.
test: lint
	$(PY) -m pytest $(PYTEST_ARGS); rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; rc=0; fi; exit $$rc

test-fast: lint
	$(PY) -m pytest $(PYTEST_ARGS) -m "not slow"; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; rc=0; fi; exit $$rc

bench: install-dev
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
