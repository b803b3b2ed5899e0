"""`vsgym plot`: learning curves from run folders (mean and band over the seeds)."""

import json
from pathlib import Path

import numpy as np
import pytest

from vsgym.cli import main
from vsgym.training.curves import RunCurve, find_runs, mean_band, read_run
from vsgym.training.train import train

ENV = "vsgym/PinholeServo-v0"
CHEAP = {"control": "kinematic", "difficulty": 0.3, "horizon": 30}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two tiny PPO runs of one env (seeds 0 and 1), evaluated at 64 and 128 steps."""
    logs = tmp_path_factory.mktemp("plot") / "logs"
    hp = logs.parent / "hp.yml"
    hp.write_text("default:\n  n_steps: 64\n  batch_size: 32\n  n_epochs: 1\n"
                  "  policy_kwargs: {net_arch: [8]}\n")  # fmt: skip
    common = dict(timesteps=128, log_folder=logs, hyperparams=hp, env_kwargs=CHEAP,
                  eval_freq=64, eval_episodes=2, save_freq=128)  # fmt: skip
    return [train(ENV, "ppo", seed=seed, **common).run_dir for seed in (0, 1)]


def test_plot_draws_the_mean_and_band_of_two_runs(runs, tmp_path, capsys):
    out, doc = tmp_path / "curves.png", tmp_path / "curves.json"
    assert main(["plot", *map(str, runs), "--out", str(out), "--json", str(doc)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (curve,) = json.loads(doc.read_text())["curves"]  # one env and algorithm
    assert (curve["env_id"], curve["algo"]) == (ENV, "ppo")
    assert curve["runs"] == [str(r) for r in runs]
    evals = [json.loads((r / "evaluations.json").read_text())["evaluations"] for r in runs]
    for metric in ("success_rate", "mean_reward"):
        values = np.array([[e[metric] for e in ev] for ev in evals])
        assert curve[metric]["timesteps"] == [64, 128]
        np.testing.assert_allclose(curve[metric]["mean"], values.mean(axis=0))
        np.testing.assert_allclose(curve[metric]["std"], values.std(axis=0))
    assert "ppo on vsgym/PinholeServo-v0: 2 run(s)" in capsys.readouterr().out
    # the log folder stands for the runs below it, less a sweep's failed tries
    import shutil

    aside = runs[0].with_name(runs[0].name + ".failed")
    shutil.copytree(runs[0], aside)
    assert find_runs([runs[0].parent.parent]) == runs
    shutil.rmtree(aside)
    assert read_run(runs[1]).seed == 1


def test_mean_band_interpolates_runs_evaluated_at_other_steps():
    a = RunCurve(Path("a"), ENV, "ppo", 0, np.array([0.0, 100, 200]),
                 np.array([0.0, 0.5, 1.0]), np.array([-3.0, -2, -1]))  # fmt: skip
    b = RunCurve(Path("b"), ENV, "ppo", 1, np.array([50.0, 150]),
                 np.array([0.0, 1.0]), np.array([-2.0, 0]))  # fmt: skip
    steps, mean, std = mean_band([a, b])
    np.testing.assert_array_equal(steps, [50, 100, 150])  # where both runs have values
    np.testing.assert_allclose(mean, [(0.25 + 0.0) / 2, (0.5 + 0.5) / 2, (0.75 + 1.0) / 2])
    np.testing.assert_allclose(std, [0.125, 0.0, 0.125])
    with pytest.raises(ValueError, match="metric must be one of"):
        mean_band([a], "median")
    late = RunCurve(Path("c"), ENV, "ppo", 2, np.array([300.0]), np.array([1.0]), np.array([0.0]))
    with pytest.raises(ValueError, match="no common steps"):
        mean_band([a, late])


def test_plot_refuses_what_is_no_run_with_exit_2(runs, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "evaluations.json").write_text('{"evaluations": []}')
    cases = {
        "holds no run": [str(empty), "--out", str(tmp_path / "f.png")],
        "does not exist": [str(tmp_path / "nope"), "--out", str(tmp_path / "f.png")],
        "no evaluation yet": [str(bad), "--out", str(tmp_path / "f.png")],
        "--out": [str(runs[0]), "--out", str(tmp_path / "f.txt")],
    }
    for message, words in cases.items():
        with pytest.raises(SystemExit) as exc:
            main(["plot", *words])
        assert exc.value.code == 2, message
        assert message in capsys.readouterr().err
    assert not (tmp_path / "f.png").exists()
