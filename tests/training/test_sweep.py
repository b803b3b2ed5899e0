"""`vsgym sweep`: one run folder per (setting, seed), a summary, same results on 1 and 2 workers."""

import json

import pytest

from vsgym.cli import main
from vsgym.training.sweep import sweep_runs


def sweep_argv(tmp_path, hp, name, workers):
    return [
        "sweep", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo", "--seeds", "0", "1",
        "--set", "learning_rate=1e-3,3e-4", "--timesteps", "128", "--hyperparams", str(hp),
        "--env-kwargs", "control=kinematic", "difficulty=0.3", "max_episode_steps=40",
        "--eval-freq", "64", "--eval-episodes", "2", "--save-freq", "128",
        "--log-folder", str(tmp_path / "logs"), "--name", name, "--workers", workers,
    ]  # fmt: skip


def test_sweep_runs_every_setting_and_seed_the_same_on_1_and_2_workers(tmp_path, capsys, tiny_ppo):
    docs = []
    for name, workers in (("one", "1"), ("two", "2")):
        assert main(sweep_argv(tmp_path, tiny_ppo, name, workers)) == 0
        folder = tmp_path / "logs" / "sweeps" / "ppo" / name
        doc = json.loads((folder / "sweep.json").read_text())
        docs.append(doc)
        assert [r["run"] for r in doc["runs"]] == [f"run0{k}-seed{k % 2}" for k in range(4)]
        for run in doc["runs"]:
            assert (folder / run["run"] / "model.zip").is_file()
            assert run["timesteps"] == 128 and run["final"]["timesteps"] == 128
            assert run["best"]["mean_reward"] >= run["final"]["mean_reward"]
        assert [s["params"] for s in doc["settings"]] == [
            {"learning_rate": 1e-3},
            {"learning_rate": 3e-4},
        ]
        assert doc["settings"][0]["seeds"] == [0, 1]
        assert "vsgym sweep" in (folder / "command.txt").read_text()
    assert docs[0] == docs[1]
    assert "summary:" in capsys.readouterr().out


def test_sweep_checks_every_setting_before_training(tmp_path, capsys, tiny_ppo):
    argv = sweep_argv(tmp_path, tiny_ppo, "bad", "1") + ["--set", "lerning_rate=0.1"]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and "unknown hyperparameters lerning_rate" in capsys.readouterr().err
    assert not (tmp_path / "logs" / "sweeps").exists()


def test_sweep_runs_are_the_product_of_values_then_seeds():
    runs = sweep_runs([0, 1], {"a": [1, 2], "b": ["x"]})
    assert runs == [(0, {"a": 1, "b": "x"}), (1, {"a": 1, "b": "x"}),
                    (0, {"a": 2, "b": "x"}), (1, {"a": 2, "b": "x"})]  # fmt: skip
    assert sweep_runs([3], {}) == [(3, {})]
