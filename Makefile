# Two commands set WaveMan up on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: demo test venv bench model model-mhomeges browser clean bridge cpu-venv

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

# The second bundled model (src/waveman/assets/mhomeges.wvm): the ten mHomeGes gestures for the TI IWR1443,
# trained on its calibrated twin and on real recordings at 1.2-1.65 m (the adopted real-data recipe; serve it
# with --adapt online). MHOMEGES is the recordings folder. The participants trained on leave out the
# cross-distance protocol's held-out ones (U813, U816, U820, U821) and two daily-motion-only ones (U826, U827),
# on whom the bundle is scored. About 15 minutes on 2 cores (the training alone: 9 minutes on one core).
MHOMEGES_TRAIN_USERS := 804,805,806,807,808,809,810,811,812,814,818,819,822,825
model-mhomeges: $(STAMP)
	@test -n "$(MHOMEGES)" || { echo "make model-mhomeges: give the recordings folder, MHOMEGES=PATH/mhomeges"; exit 2; }
	test -f data/twin.h5 || OMP_NUM_THREADS=1 $(BIN)/waveman simulate --preset mhomeges-twin --out data/twin.h5 --workers 2 --seed 0
	test -f data/mhomeges-near.h5 || $(BIN)/waveman import mhomeges $(MHOMEGES) --out data/mhomeges-near.h5 \
		--distances 1.2,1.35,1.5,1.65 --users $(MHOMEGES_TRAIN_USERS)
	# 400 self-training anchors (not 500) keep the shipped bundle under 5 MB
	OMP_NUM_THREADS=1 $(BIN)/waveman train --data data/twin.h5 --data data/mhomeges-near.h5 --recipe real --seed 0 \
		--anchors 400 --threads 1 --cache-dir runs/.features --out runs/mhomeges --publish src/waveman/assets/mhomeges.wvm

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
