"""`vsgym sweep`: one run folder per (setting, seed), a summary, same results on 1 and 2 workers."""

import json

import pytest

from vsgym.cli import main
from vsgym.training.sweep import sweep_runs


def sweep_argv(tmp_path, hp, name, workers):
    return [
        "sweep", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo", "--seeds", "0", "1",
        "--set", "learning_rate=1e-3,3e-4", "--timesteps", "128", "--hyperparams", str(hp),
        "--env-kwargs", "control=kinematic", "difficulty=0.3", "horizon=40",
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
            best, final = run["best"], run["final"]  # success rate first, then return
            assert (best["success_rate"], best["mean_reward"]) >= (
                final["success_rate"],
                final["mean_reward"],
            )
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


def test_an_interrupted_sweep_resumes_without_retraining_its_finished_runs(
    tmp_path, monkeypatch, tiny_ppo
):
    import vsgym.training.sweep as sw

    real, trained = sw._train_run, []

    def recording(run, interrupt=None):
        trained.append(run.name)
        if run.name == interrupt:
            raise KeyboardInterrupt  # Ctrl-C during the second run
        return real(run)

    def patch(interrupt=None):
        fn = lambda run: recording(run, interrupt)  # noqa: E731
        fn.__module__, fn.__qualname__ = real.__module__, real.__qualname__  # same task hash
        monkeypatch.setattr(sw, "_train_run", fn)

    def argv(name):
        words = sweep_argv(tmp_path, tiny_ppo, name, "1")
        at = words.index("--set")
        return words[:at] + words[at + 2 :]  # no grid: two runs, seeds 0 and 1

    patch(interrupt="run01-seed1")
    assert main(argv("cut")) == 130
    folder = tmp_path / "logs" / "sweeps" / "ppo" / "cut"
    assert not (folder / "sweep.json").exists() and len(list((folder / ".tasks").iterdir())) == 1
    patch()
    trained.clear()
    assert main(argv("cut") + ["--resume"]) == 0
    assert trained == ["run01-seed1"]  # run00 was not trained again
    assert not (folder / ".tasks").exists()  # complete: nothing left to resume
    assert main(argv("whole")) == 0
    whole = tmp_path / "logs" / "sweeps" / "ppo" / "whole" / "sweep.json"
    assert json.loads((folder / "sweep.json").read_text()) == json.loads(whole.read_text())
