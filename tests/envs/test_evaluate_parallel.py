"""`vsgym evaluate` on every backend: the same episodes, the same JSON."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from vsgym.cli import main
from vsgym.envs.evaluation import evaluate_policy
from vsgym.envs.policies import AnalyticPolicy

ENV = "vsgym/PinholeServo-v0"
CHEAP = {"control": "kinematic", "difficulty": 0.3, "max_episode_steps": 60}


def without_timing(path):
    doc = json.loads(path.read_text())
    doc.pop("seconds")
    return json.dumps(doc, sort_keys=True)


def test_evaluate_json_is_identical_on_every_backend(tmp_path):
    pytest.importorskip("ray")
    base = ["evaluate", "--env", ENV, "--controller", "sdelta", "--episodes", "5", "--seed", "7"]
    base += ["--episodes-per-task", "2", "--env-kwargs"] + [f"{k}={v}" for k, v in CHEAP.items()]
    docs = []
    for k, backend in enumerate(
        [["--workers", "1"], ["--workers", "2"], ["--backend", "ray", "--workers", "2"]]
    ):
        js = tmp_path / f"e{k}.json"
        assert main(base + ["--json", str(js), *backend]) == 0
        docs.append(without_timing(js))
    assert docs[0] == docs[1] == docs[2]
    assert json.loads(docs[0])["episodes"] == 5


def test_chunked_episodes_equal_one_env_in_sequence():
    policy = AnalyticPolicy("points")
    frames = []
    seq = evaluate_policy(
        ENV, policy, 3, seed=2, env_kwargs=CHEAP, on_frame=lambda env, k: frames.append(k)
    )
    par = evaluate_policy(
        ENV, policy, 3, seed=2, env_kwargs=CHEAP, episodes_per_task=1, workers=2, frames_of=1
    )
    assert [e.seed for e in par.episodes] == [2, 3, 4]
    for a, b in zip(seq.episodes, par.episodes):
        assert a.steps == b.steps and a.end_reason == b.end_reason
        np.testing.assert_array_equal(a.uv, b.uv)
        np.testing.assert_array_equal(a.pose_errors, b.pose_errors)
    assert len(par.frames) == frames.count(1) == par.episodes[1].steps + 1
    assert par.frames[0].ndim == 3 and seq.frames == []
    with pytest.raises(ValueError, match="on_frame runs in this process"):
        evaluate_policy(ENV, policy, 1, on_frame=lambda env, k: None, workers=2)
    with pytest.raises(ValueError, match="frames_of must be an episode"):
        evaluate_policy(ENV, policy, 2, frames_of=2)


LOOP = "for i in range(10_000_000): pass"


def _loops(k):
    """Wall seconds of k copies of a pure-Python loop run at once."""
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", LOOP]) for _ in range(k)]
    for proc in procs:
        proc.wait()
    return time.perf_counter() - t0


def _available():
    """How much faster two processes run at once than one after the other, now."""
    return 2 * _loops(1) / _loops(2)


@pytest.mark.slow
def test_two_workers_evaluate_at_least_1_6_times_faster():
    # the claim holds for an idle 2-core machine. This one is shared: take the
    # least-disturbed time of each setting over up to three alternating tries, and
    # before failing, probe again, so that load arriving mid-test skips, not fails
    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs 2 CPUs")
    available = _available()
    if available < 1.8:
        pytest.skip(f"the machine is busy: two processes run x{available:.2f} faster, not x2")
    kwargs = {"feature_source": "detected"}
    best = {1: float("inf"), 2: float("inf")}
    for _ in range(3):
        for workers in (1, 2):
            t0 = time.perf_counter()
            evaluate_policy(ENV, AnalyticPolicy("sdelta"), 24, env_kwargs=kwargs, workers=workers)
            best[workers] = min(best[workers], time.perf_counter() - t0)
        if best[1] / best[2] >= 1.6:
            return
    available = _available()
    if available < 1.8:
        pytest.skip(f"the machine got busy: two processes now run x{available:.2f} faster")
    assert best[1] / best[2] >= 1.6, best
