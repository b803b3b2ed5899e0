"""rl-baselines3-zoo on the vsgym envs: the shipped hyperparameter files, a tiny run."""

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import vsgym.envs  # noqa: F401  (registers the ids)
from vsgym.cli import main
from vsgym.envs import ENV_IDS, MODEL_ENV_IDS
from vsgym.training.algorithms import get_algorithm, load_model
from vsgym.training.config import ALGOS, config_to_dict, hyperparams_file, load_hyperparams

ROOT = Path(__file__).resolve().parents[2]
# model attributes that both tools must set alike (schedules compared at the start)
SCALARS = ("gamma", "batch_size", "n_steps", "n_epochs", "gae_lambda", "ent_coef",
           "buffer_size", "learning_starts", "tau", "top_quantiles_to_drop_per_net")  # fmt: skip


def zoo_model(algo, env_id, folder):
    """The model rl-zoo3 builds from the packaged file's entry of ``env_id``."""
    from rl_zoo3.exp_manager import ExperimentManager

    exp = ExperimentManager(argparse.Namespace(), algo, env_id, str(folder),
                            config=str(hyperparams_file(algo)), eval_freq=-1, device="cpu",
                            verbose=0, seed=0)  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        model, _ = exp.setup_experiment()
    return model


def test_rl_zoo3_reads_the_shipped_files_as_vsgym_does(tmp_path):
    """Every entry builds in rl-zoo3, with the values ``vsgym train`` uses."""
    for algo in ALGOS:
        for k, env_id in enumerate(ENV_IDS + MODEL_ENV_IDS):
            config = load_hyperparams(algo, env_id)
            model = zoo_model(algo, env_id, tmp_path / f"{algo}{k}")
            try:
                assert isinstance(model, get_algorithm(algo).sb3_class())
                assert model.n_envs == config.n_envs
                values = config_to_dict(config)
                for key in SCALARS:
                    if key in values:
                        assert getattr(model, key) == values[key], (algo, env_id, key)
                assert model.lr_schedule(1.0) == pytest.approx(config.learning_rate)
                ours = get_algorithm(algo).sb3_class()(
                    config.policy, model.env, device="cpu", **_kwargs(config)
                )
                assert str(model.policy) == str(ours.policy), (algo, env_id)  # same networks
            finally:
                model.env.close()


def _kwargs(config):
    from vsgym.training.config import model_kwargs

    return model_kwargs(config)


@pytest.mark.slow
def test_rl_zoo3_trains_on_a_vsgym_env_and_vsgym_evaluates_its_model(tmp_path, capsys):
    """`python -m rl_zoo3.train` with the shipped ppo.yml and a tiny budget (about 20 s)."""
    logs = tmp_path / "zoo"
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "vsgym/PinholeServo-v0",
           "--gym-packages", "vsgym.envs", "-n", "256", "-conf",
           str(ROOT / "training" / "hyperparams" / "ppo.yml"), "-params", "n_steps:64", "n_envs:1",
           "batch_size:32", "n_epochs:1", "-f", str(logs), "--seed", "0", "--eval-freq", "-1",
           "--device", "cpu", "--verbose", "0"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = logs / "ppo" / "vsgym-PinholeServo-v0_1"  # the same folder naming as vsgym train
    model = run / "vsgym-PinholeServo-v0.zip"
    assert model.is_file()
    trained = load_model(model)  # the -params override on top of the file's entry
    assert (trained.n_steps, trained.n_epochs, trained.num_timesteps) == (64, 1, 256)
    # no record beside the zip: vsgym evaluate reads PPO from the zip's data
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--env", "vsgym/PinholeServo-v0", "--model", str(model), "--episodes",
            "1", "--env-kwargs", "horizon=20", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["algo"] == "ppo" and doc["episodes"] == 1
