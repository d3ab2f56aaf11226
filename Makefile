# Everything bootstraps from nothing: `make test` and `make demo` create .venv on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test demo lint bench peers clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	rm -rf build/demo
	$(PY) -m robot experiment --out build/demo

lint: $(STAMP)
	$(PY) -m ruff check torch_causal_pc robot tests examples benchmarks

peers: $(STAMP)
	$(PY) -m pip install --quiet -e ".[peers]"

bench: peers
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
