# Each target bootstraps .venv itself; run them on a fresh clone in any order.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check
# torch, when an extra needs it, must be the CPU build on local disk: install
# torch==2.13.0 before `.[train]`, never a bare `torch`.

.PHONY: demo test lint docs bench figures clean zoom-agent zoom-tune zoom-study

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e .
	touch $@

$(VENV)/.envs: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e '.[envs]'
	touch $@ $(VENV)/.core

# torch first: the CPU build on local disk, so that stable-baselines3 does not pull CUDA
$(VENV)/.dev: pyproject.toml | $(BIN)/python
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[envs,train,dev,ray,docs]'
	touch $@ $(VENV)/.core $(VENV)/.envs $(VENV)/.docs

# the site's build needs the envs: each env id's page shows the spaces of gym.make(id)
$(VENV)/.docs: pyproject.toml | $(BIN)/python
	$(PIP) install -q -e '.[envs,docs]'
	touch $@ $(VENV)/.core $(VENV)/.envs

# The main job: one episode of the fisheye env, sphere features detected on the image.
demo: $(VENV)/.envs
	$(BIN)/vsgym evaluate --env vsgym/FisheyeServo-v0 --controller sdelta --episodes 1 \
		--seed 0 --env-kwargs feature_source=detected --out runs/demo \
		--json runs/demo/summary.json --video runs/demo/fisheye.mp4
	$(BIN)/vsgym servo --target square --features points --camera pinhole --seed 0 \
		--out runs/demo/freecam --json runs/demo/freecam/summary.json

# The documentation site into build/site; --strict: a broken link or reference fails.
docs: $(VENV)/.docs
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

lint: $(VENV)/.dev
	$(BIN)/ruff check .

test: $(VENV)/.dev lint
	$(BIN)/pytest -q

# The shipped zoom agent (envs/models/zoom_agent.json records this command and its run),
# then the comparison of docs/reproductions/zoom-control.md on 200 held-out seeds.
zoom-agent: $(VENV)/.dev
	$(BIN)/vsgym train --env vsgym/ZoomControlFast-v0 --algo ppo --seed 0 --log-folder runs/zoom-train \
		--eval-freq 20000 --eval-episodes 20 --save-freq 10000

# The rules tuned on training seeds with the agent's budget (25 x 20 = 500 episodes each),
# shipped beside the agent; the study adds a tuned row per rule.
zoom-tune: $(VENV)/.dev
	$(BIN)/vsgym study zoom --tune --policies zoom-to,margin-zoom,heuristic-zoom,tordoff-murray \
		--candidates 25 --tune-episodes 20 --workers 2 --json runs/zoom-tune/zoom_rules.json
	cp runs/zoom-tune/zoom_rules.json envs/models/zoom_rules.json

zoom-study: $(VENV)/.dev
	$(BIN)/vsgym study zoom --episodes 200 --workers 2 --json runs/zoom-study/zoom.json --out runs/zoom-study
	cp runs/zoom-study/zoom.png docs/zoom-comparison.png

# Benchmarks run in their own environment, with panda-gym as the reference.
.venv-bench/.ok: pyproject.toml
	$(PYTHON) -m venv .venv-bench
	.venv-bench/bin/python -m pip --disable-pip-version-check install -q -e '.[envs,ray]' panda-gym==3.0.7
	touch $@

bench: .venv-bench/.ok
	.venv-bench/bin/python benchmarks/bench_freecam.py
	.venv-bench/bin/python benchmarks/bench_convergence.py
	.venv-bench/bin/python benchmarks/bench_envs.py
	.venv-bench/bin/python benchmarks/bench_batched.py --json runs/bench/batched.json
	.venv-bench/bin/python benchmarks/bench_zoom_detection.py
	.venv-bench/bin/python benchmarks/bench_parallel.py

# The figures under docs/, regenerated from the commands that produce them.
figures: $(VENV)/.envs
	$(BIN)/vsgym servo --target square --camera pinhole --seed 0 --out runs/figures/pinhole
	$(BIN)/vsgym servo --target tahri6 --camera unified --xi 1.71 --seed 0 --out runs/figures/unified
	cp runs/figures/pinhole/servo.png docs/servo-points-pinhole-square.png
	cp runs/figures/unified/servo.png docs/servo-points-unified-tahri6.png
	$(BIN)/vsgym study convergence --target square --out runs/figures/table1
	$(BIN)/vsgym study convergence --target square --noisy --out runs/figures/table1-noisy
	$(BIN)/vsgym study convergence --target tahri6 --features sdelta,sdelta-all,it-all,points \
		--out runs/figures/table2
	$(BIN)/vsgym study convergence --target square --camera unified --xi 1.71 \
		--out runs/figures/table1-fisheye
	cp runs/figures/table1/convergence.png docs/convergence-table1.png
	cp runs/figures/table1-noisy/convergence.png docs/convergence-table1-noisy.png
	cp runs/figures/table2/convergence.png docs/convergence-table2.png
	cp runs/figures/table1-fisheye/convergence.png docs/convergence-table1-fisheye.png
	$(BIN)/vsgym experiment malis2003 --out runs/figures/malis2003
	cp runs/figures/malis2003/malis2003.png docs/malis2003-zoom.png
	$(BIN)/vsgym study robustness --controller invariant --target malis7 \
		--x focal:-0.8:0.8 --y depthdist:-0.05:0.05 --grid 41 --out runs/figures/robustness
	cp runs/figures/robustness/robustness.png docs/robustness-invariant-malis7-focal-depthdist.png
	$(BIN)/vsgym evaluate --env vsgym/FisheyeServo-v0 --controller sdelta --episodes 20 --seed 0 \
		--env-kwargs feature_source=detected --out runs/figures/fisheye-eval \
		--video runs/figures/fisheye-eval/episode.gif
	cp runs/figures/fisheye-eval/evaluate.png docs/evaluate-fisheye-sdelta-detected.png
	$(BIN)/python -c "import imageio.v3 as iio; iio.imwrite('docs/fisheye-episode-frame.png', \
		iio.imread('runs/figures/fisheye-eval/episode.gif', index=40)[..., :3])"

clean:
	rm -rf $(VENV) .venv-bench runs build dist *.egg-info .pytest_cache .ruff_cache .hypothesis
