# make demo | make test | make bench -- each bootstraps .venv on a fresh machine.
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed
PY     := $(VENV)/bin/python

.PHONY: demo test bench figures lint clean native

$(STAMP): pyproject.toml
	@$(PYTHON) -m venv --help >/dev/null 2>&1 || { apt-get update && apt-get install -y python3-venv; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); apt-get update && apt-get install -y python3-venv && $(PYTHON) -m venv $(VENV); }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,native]'
	@touch $(STAMP)

# the hot path compiled (tasknet/native.py): only what changed is rebuilt; a machine without a C compiler
# or Python's headers runs the same sources interpreted
native: $(STAMP)
	@command -v cc >/dev/null || { apt-get update && apt-get install -y gcc python3-dev; } || true
	@$(PY) -m tasknet.build_native || true

demo: native
	$(VENV)/bin/tasknet simulate scenarios/paper.toml --out runs/demo-inprocess
	$(VENV)/bin/tasknet up scenarios/paper.toml --out runs/demo
	$(VENV)/bin/tasknet bounds scenarios/paper.toml --figure runs/demo/figures/bounds_theorem_vs_tight.png

# two at a time (pytest-xdist, a test file per worker: its shared runs made once), then alone what times itself
# on the wall clock; `$(PY) -m pytest -m "not cluster and not wallclock" -n 2` is the fast loop
test: native
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -n 2 --dist loadfile -m "not wallclock"
	$(PY) -m pytest -m wallclock

# every README picture from fresh runs; the viewers render on the CPU (mesa's lavapipe, Chromium's SwiftShader)
figures: native
	@{ command -v chromium >/dev/null && dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; } || \
		{ apt-get update && apt-get install -y mesa-vulkan-drivers chromium; }
	$(PY) docs/make_figures.py

bench: native
	$(PY) bench/run.py --out bench.json

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) runs bench.json .pytest_cache .hypothesis build/native
