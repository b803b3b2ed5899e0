# Each target bootstraps .venv itself; run them on a fresh clone in any order.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check
# torch, when an extra needs it, must be the CPU build on local disk: install
# torch==2.13.0 before `.[train]`, never a bare `torch`.

.PHONY: demo test lint bench figures clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e .
	touch $@

$(VENV)/.dev: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e '.[dev]'
	touch $@ $(VENV)/.core

demo: $(VENV)/.core
	$(BIN)/vsgym servo --target square --features points --camera pinhole --seed 0 \
		--out runs/demo --json runs/demo/summary.json

lint: $(VENV)/.dev
	$(BIN)/ruff check .

test: $(VENV)/.dev lint
	$(BIN)/pytest -q

bench: $(VENV)/.core
	$(BIN)/python benchmarks/bench_freecam.py

# The README's figures, regenerated from the commands that produce them.
figures: $(VENV)/.core
	$(BIN)/vsgym servo --target square --camera pinhole --seed 0 --out runs/figures/pinhole
	$(BIN)/vsgym servo --target tahri6 --camera unified --xi 1.71 --seed 0 --out runs/figures/unified
	cp runs/figures/pinhole/servo.png docs/servo-points-pinhole-square.png
	cp runs/figures/unified/servo.png docs/servo-points-unified-tahri6.png
	$(BIN)/vsgym experiment malis2003 --out runs/figures/malis2003
	cp runs/figures/malis2003/malis2003.png docs/malis2003-zoom.png
	$(BIN)/vsgym study robustness --controller invariant --target malis7 \
		--x focal:-0.8:0.8 --y depthdist:-0.05:0.05 --grid 41 --out runs/figures/robustness
	cp runs/figures/robustness/robustness.png docs/robustness-invariant-malis7-focal-depthdist.png

clean:
	rm -rf $(VENV) runs build dist *.egg-info .pytest_cache .ruff_cache .hypothesis
