# make demo | make test | make bench -- each bootstraps .venv on a fresh machine.
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed
PY     := $(VENV)/bin/python

.PHONY: demo test bench figures lint clean

$(STAMP): pyproject.toml
	@$(PYTHON) -m venv --help >/dev/null 2>&1 || { apt-get update && apt-get install -y python3-venv; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); apt-get update && apt-get install -y python3-venv && $(PYTHON) -m venv $(VENV); }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/tasknet simulate scenarios/paper.toml --out runs/demo-inprocess
	$(VENV)/bin/tasknet up scenarios/paper.toml --out runs/demo
	$(VENV)/bin/tasknet bounds scenarios/paper.toml --figure runs/demo/figures/bounds_theorem_vs_tight.png

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest

# every README picture from fresh runs; the viewers render on the CPU (mesa's lavapipe, Chromium's SwiftShader)
figures: $(STAMP)
	@{ command -v chromium >/dev/null && dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; } || \
		{ apt-get update && apt-get install -y mesa-vulkan-drivers chromium; }
	$(PY) docs/make_figures.py

bench: $(STAMP)
	$(PY) bench/run.py --out bench.json

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) runs bench.json .pytest_cache .hypothesis
