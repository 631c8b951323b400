# tree_growth: `make demo` grows a tree into Suzanne and writes out/; `make test` runs every test.
# Both start from nothing but Python 3.11 and pip.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-core build bench system-deps clean

$(STAMP): requirements.txt requirements-dev.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m tree_growth grow --primitive monkey --seed 0 --attraction-points 6000 \
	  --out out/tree.blend --png out/tree.png --glb out/tree.glb --json out/tree.json

# Headless GPU (picking tests) needs EGL + Mesa; the glTF validator needs node + npm.
system-deps:
	bash scripts/system_deps.sh

test: $(STAMP) system-deps
	$(PY) -m pytest tests -q

test-core: $(STAMP)
	$(PY) -m pytest tests/core -q

build: $(STAMP)
	$(PY) scripts/build_extension.py

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf build dist out
