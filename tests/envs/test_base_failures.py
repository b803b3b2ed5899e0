"""benchmarks/base_failures.py: each failed episode of an analytic base, classified."""

import importlib.util
import json
from pathlib import Path

import numpy as np

SPEC = importlib.util.spec_from_file_location(
    "base_failures", Path(__file__).resolve().parents[2] / "benchmarks" / "base_failures.py"
)
base_failures = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(base_failures)


def trace(steps, end_reason=None, success=False, pose=0.1, rot=20.0, action=0.5):
    last = {"end_reason": end_reason, "is_success": success, "pose_error_m": pose,
            "rotation_error_deg": rot, "base_action": np.full(6, action / np.sqrt(6))}  # fmt: skip
    return [{}] * steps + [last]


def test_every_kind_of_failure_is_named():
    kind = lambda t, limit=False: base_failures.classify(t, limit)["kind"]  # noqa: E731
    assert kind(trace(40, "success", success=True)) is None
    assert kind(trace(4, "lost_features")) == "lost at the start"
    assert kind(trace(11, "lost_features")) == "lost later"
    assert kind(trace(30, "joint_limit")) == "joint limit"
    assert kind(trace(300), limit=True) == "held at a joint limit"
    assert kind(trace(300, pose=0.004, rot=0.8)) == "slow near the goal"
    assert kind(trace(300, action=1e-4)) == "stalled"
    assert kind(trace(300, pose=0.004, rot=3.0)) == "moving, no convergence"
    row = base_failures.classify(trace(300, action=0.5), False)
    assert row["steps"] == 300 and np.isclose(row["base_action_norm"], 0.5)


def test_it_runs_the_base_alone_on_seeded_episodes(tmp_path, capsys):
    js = tmp_path / "f.json"
    argv = ["--env", "vsgym/ResidualServoMalis7-v0", "--controller", "points/current/constant@4"]
    argv += ["--env-kwargs", "pp_error=40", "max_episode_steps=5", "--episodes", "2"]
    assert base_failures.main(argv + ["--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert [r["seed"] for r in doc["episodes"]] == [20000, 20001]
    assert doc["env_kwargs"]["base_gain"] == 4.0 and sum(doc["counts"].values()) == 2
    assert all(r["steps"] <= 5 and r["kind"] != "slow near the goal" for r in doc["episodes"])
    assert "points/current/constant@4" in capsys.readouterr().out
