# Two commands set WaveMan up on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: demo test venv bench model browser clean bridge cpu-venv

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(TEST_STAMP)

venv: $(STAMP)

# The dashboard's browser tests drive Debian's Chromium (no browser download at test time).
browser:
	@if command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	else echo "chromium not found and not root: the browser tests will be skipped"; fi

demo: $(STAMP)
	$(BIN)/waveman demo

test: $(TEST_STAMP) browser
	OMP_NUM_THREADS=2 $(BIN)/python -m pytest

# Regenerates the bundled default model (src/waveman/assets/default.wvm) from the simulator.
# About 35 minutes on 2 cores: simulate the paper preset, then train "ours" on all six positions.
# One thread keeps the training bit-reproducible.
model: $(STAMP)
	test -f data/paper.h5 || OMP_NUM_THREADS=1 $(BIN)/waveman simulate --preset paper --out data/paper.h5 --workers 2 --seed 0
	OMP_NUM_THREADS=1 $(BIN)/waveman train --data data/paper.h5 --train-positions P1,P2,P3,P4,P5,P6 --method ours \
		--seed 0 --threads 1 --cache-dir runs/.features --out runs/default --publish src/waveman/assets/default.wvm

# The robot bridge as one file that Python 3.8+ runs with nothing installed (copy it to the robot).
BRIDGE ?= dist/waveman-robot.pyz
bridge:
	PYTHONPATH=src $(PY) -m waveman.robot.pack $(BRIDGE)

# torch's CPU build (PyPI's Linux wheel is the CUDA one), then WaveMan: for a machine without a GPU.
cpu-venv: | $(BIN)/python
	$(BIN)/python -m pip install -q torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
	$(BIN)/python -m pip install -q -e .
	touch $(STAMP)

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache
