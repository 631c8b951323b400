# tree_growth: `make demo` grows a tree into Suzanne and writes out/; `make test` runs every test
# under both Python lines of Blender. Both start from nothing but Python 3.13 and 3.11 with pip
# (scripts/find_python.sh finds them on the PATH or through pyenv; PYTHON313=/path overrides).
#   .venv        Python 3.13 + bpy 5.2.3 (Blender 5.2 LTS; the 5.1+ line)  - demo, build, bench
#   .venv-bpy50  Python 3.11 + bpy 5.0.1 (Blender 5.0; the 4.2-5.0 line)   - second test run
VENV := .venv
PY := $(VENV)/bin/python
VENV50 := .venv-bpy50
PY50 := $(VENV50)/bin/python
REQS := requirements.txt requirements-dev.txt

.PHONY: demo test test-core test-main test-bpy50 build bench system-deps venvs clean

$(VENV)/.installed: $(REQS)
	py=$$(scripts/find_python.sh 3.13) && "$$py" -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements-dev.txt
	touch $@

$(VENV50)/.installed: $(REQS)
	py=$$(scripts/find_python.sh 3.11) && "$$py" -m venv $(VENV50)
	$(PY50) -m pip install --quiet -r requirements-dev.txt
	touch $@

venvs: $(VENV)/.installed $(VENV50)/.installed

demo: $(VENV)/.installed
	$(PY) -m tree_growth grow --primitive monkey --seed 0 --attraction-points 6000 \
	  --out out/tree.blend --png out/tree.png --glb out/tree.glb --json out/tree.json

# Headless GPU (picking tests) needs EGL + Mesa; the glTF validator needs node + npm.
system-deps:
	bash scripts/system_deps.sh

# Every test under Blender 5.2 (Python 3.13), then every test again under Blender 5.0 (Python 3.11).
test: test-main test-bpy50

test-main: $(VENV)/.installed system-deps
	$(PY) -m pytest tests -q

test-bpy50: $(VENV50)/.installed system-deps
	$(PY50) -m pytest tests -q

test-core: $(VENV)/.installed
	$(PY) -m pytest tests/core -q

# The zips for both Python lines; each is validated by the builder of a matching Blender.
build: $(VENV)/.installed $(VENV50)/.installed
	$(PY) scripts/build_extension.py --builder-python $(PY50)

bench: $(VENV)/.installed
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf build dist out
