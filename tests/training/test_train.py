"""The training toolkit: tiny budgets (SB3 test_run style); the learning check: test_learning."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from vsgym.cli import main
from vsgym.training.config import (
    ALGOS,
    LinearSchedule,
    PPOConfig,
    apply_overrides,
    load_hyperparams,
    make_config,
    model_kwargs,
)
from vsgym.training.train import (
    EVAL_SEED,
    TEST_SEED,
    evaluate_model,
    latest_checkpoint,
    make_env,
    train,
)

ENV = "vsgym/PinholeServo-v0"
CHEAP = {"control": "kinematic", "difficulty": 0.3, "horizon": 40}
TINY_SAC = """
default:
  buffer_size: 1000
  learning_starts: 16
  batch_size: 16
  policy_kwargs: {net_arch: [16, 16]}
"""


@pytest.fixture
def tiny(tmp_path):
    def write(text, name="hp.yml"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


def tiny_train(tmp_path, hp, algo="ppo", **kwargs):
    opts = dict(
        timesteps=128,
        log_folder=tmp_path / "logs",
        hyperparams=hp,
        env_kwargs=CHEAP,
        eval_freq=64,
        eval_episodes=2,
        save_freq=64,
    )
    opts.update(kwargs)
    return train(ENV, algo, **opts)


def event_files(run_dir):
    return sorted(p for p in (run_dir / "tensorboard").rglob("events.out.tfevents.*"))


# -- hyperparameters ------------------------------------------------------------------------


def test_packaged_hyperparams_load_for_every_env_and_algo():
    from vsgym.envs import ENV_IDS, MODEL_ENV_IDS, PIXEL_ENV_ID

    assert ALGOS == ("ppo", "sac", "tqc")
    for algo in ALGOS:
        for env_id in ENV_IDS + MODEL_ENV_IDS:
            config = load_hyperparams(algo, env_id)
            policy = "CnnPolicy" if env_id == PIXEL_ENV_ID else "MlpPolicy"  # images: a CNN
            assert config.n_timesteps > 0 and config.policy == policy
            assert "policy_kwargs" in model_kwargs(config)
            assert config.env_kwargs == {}  # `train --env X` trains gym.make(X)


def test_a_hyperparameter_file_with_env_settings_is_refused(tiny):
    hp = tiny(f"default:\n  gamma: 0.9\n{ENV}:\n  env_kwargs: {{control: kinematic}}\n")
    with pytest.raises(ValueError, match=f"env_kwargs in the entries {ENV}.*--env-kwargs"):
        load_hyperparams("ppo", "vsgym/ZoomServo-v0", hp)  # refused whatever the env


def test_tqc_has_typed_hyperparameters():
    config = load_hyperparams("TQC", ENV)
    assert config.top_quantiles_to_drop_per_net == 2
    assert model_kwargs(config)["policy_kwargs"] == {
        "net_arch": [256, 256], "n_critics": 5, "n_quantiles": 25
    }  # fmt: skip
    with pytest.raises(ValueError, match="n_quantiles"):  # a TQC-only policy argument
        make_config("sac", {"policy_kwargs": {"n_quantiles": 10}})
    with pytest.raises(ValueError, match="n_critics"):
        make_config("tqc", {"policy_kwargs": {"n_critics": 0}})
    with pytest.raises(ValueError, match="not trained here: trainable algorithms are ppo, sac"):
        make_config("a2c", {})


def test_env_entry_overrides_default(tiny):
    hp = tiny(f"default:\n  gamma: 0.9\n  n_steps: 64\n{ENV}:\n  n_steps: 128\n")
    config = load_hyperparams("ppo", ENV, hp)
    assert isinstance(config, PPOConfig)
    assert (config.n_steps, config.gamma) == (128, 0.9)
    other = load_hyperparams("ppo", "vsgym/ZoomServo-v0", hp)
    assert (other.n_steps, other.gamma) == (64, 0.9)


def test_unknown_and_badly_typed_keys_raise(tiny):
    with pytest.raises(ValueError, match="n_stepz"):
        load_hyperparams("ppo", ENV, tiny(f"default:\n  gamma: 0.9\n{ENV}:\n  n_stepz: 8\n"))
    with pytest.raises(ValueError, match="vsgym/PinholeServo-v1"):  # a misspelt env id
        load_hyperparams("ppo", ENV, tiny("vsgym/PinholeServo-v1:\n  gamma: 0.9\n"))
    with pytest.raises(ValueError, match="buffer_size"):  # a SAC key in a PPO config
        make_config("ppo", {"buffer_size": 10})
    with pytest.raises(ValueError, match="n_steps"):
        make_config("ppo", {"n_steps": "64"})
    with pytest.raises(ValueError, match="n_steps"):
        make_config("ppo", {"n_steps": 0})
    with pytest.raises(ValueError, match="nn.ReLU"):  # names from a whitelist, no eval
        make_config("ppo", {"policy_kwargs": {"activation_fn": "nn.ReLU"}})
    with pytest.raises(ValueError, match="features_extractor"):
        make_config("sac", {"policy_kwargs": {"features_extractor": 1}})
    with pytest.raises(ValueError, match="ortho_init"):
        make_config("sac", {"policy_kwargs": {"ortho_init": False}})
    with pytest.raises(ValueError, match="learning_rate"):
        make_config("ppo", {"learning_rate": "__import__('os')"})
    with pytest.raises(ValueError, match="clip_range"):
        make_config("ppo", {"clip_range": "lin_1e-3e"})
    with pytest.raises(ValueError, match="dqn"):
        make_config("dqn", {})


def test_schedules_activations_and_net_arch_are_plain_yaml():
    from torch import nn

    config = make_config(
        "ppo",
        {
            "learning_rate": "lin_1e-3",
            "policy_kwargs": {"net_arch": {"pi": [32], "vf": [64, 64]}, "activation_fn": "relu"},
        },
    )
    kwargs = model_kwargs(config)
    assert kwargs["learning_rate"] == LinearSchedule(1e-3)
    assert kwargs["learning_rate"](0.5) == pytest.approx(5e-4)
    assert kwargs["policy_kwargs"] == {
        "net_arch": {"pi": [32], "vf": [64, 64]},
        "activation_fn": nn.ReLU,
    }


# -- runs --------------------------------------------------------------------------------------


def test_tiny_ppo_run_writes_the_run_folder(tmp_path, capsys, tiny_ppo):
    hp = tiny_ppo
    logs = tmp_path / "logs"
    argv = ["train", "--env", ENV, "--algo", "PPO", "--timesteps", "128", "--log-folder",
            str(logs), "--hyperparams", str(hp), "--env-kwargs", "control=kinematic",
            "difficulty=0.3", "horizon=40", "--eval-freq", "64", "--eval-episodes",
            "2", "--save-freq", "64", "--set", "n_epochs=2", "--set",
            "policy_kwargs.net_arch=[8,8]", "--final-episodes", "2"]  # fmt: skip
    assert main(argv) == 0
    run_dir = logs / "ppo" / "vsgym-PinholeServo-v0_1"  # --algo PPO is ppo
    out = capsys.readouterr().out
    assert str(run_dir) in out
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["n_steps"] == 64 and config["n_timesteps"] == 128
    assert config["n_epochs"] == 2 and config["policy_kwargs"]["net_arch"] == [8, 8]  # --set
    assert config["env_kwargs"] == CHEAP  # what was typed, nothing else
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    assert args["algo"] == "ppo" and args["timesteps"] == 128
    assert args["overrides"] == {"n_epochs": 2, "policy_kwargs.net_arch": [8, 8]}
    command = (run_dir / "command.txt").read_text()
    assert command.startswith("vsgym train --env " + ENV) and "--set n_epochs=2" in command
    assert latest_checkpoint(run_dir)[0] == 128
    assert (run_dir / "checkpoints" / "model_64_steps.zip").is_file()
    assert event_files(run_dir)
    evaluations = json.loads((run_dir / "evaluations.json").read_text())
    assert evaluations["eval_seed"] == EVAL_SEED
    assert (evaluations["env_id"], evaluations["algo"]) == (ENV, "ppo")
    history = evaluations["evaluations"]
    assert [e["timesteps"] for e in history] == [64, 128]
    assert all(len(e["episode_rewards"]) == 2 for e in history)
    # the best: the highest success rate, then the highest return, the first among equals
    key = [(e["success_rate"], e["mean_reward"]) for e in history]
    assert evaluations["best"] == history[key.index(max(key))]
    (segment,) = evaluations["segments"]
    assert segment["end_timesteps"] == 128 and segment["wall_time_s"] > 0
    assert 0 < history[0]["wall_time_s"] <= history[1]["wall_time_s"] <= segment["wall_time_s"]
    assert (run_dir / "best_model.zip").is_file() and (run_dir / "model.zip").is_file()
    # the records beside the models
    for name, steps in (("model", 128), ("best_model", evaluations["best"]["timesteps"])):
        record = json.loads((run_dir / f"{name}.json").read_text())
        assert (record["env_id"], record["algo"], record["env_kwargs"]) == (ENV, "ppo", CHEAP)
        assert record["command"] == command.strip() and record["timesteps"] == 128
        assert record["timesteps_trained"] == steps
        assert record["wall_time_s"] == segment["wall_time_s"]
        assert [e["timesteps"] for e in record["evaluations"]] == [64, 128]
        assert record["hyperparameters"] == config
    # the final evaluation: the best model on the test seeds, printed
    final = json.loads((run_dir / "final_evaluation.json").read_text())
    assert final["model"] == "best_model.zip" and final["seed"] == TEST_SEED
    assert final["episodes"] == 2
    assert json.loads((run_dir / "best_model.json").read_text())["final_evaluation"] == final
    assert "held-out success of best_model.zip" in out and "seeds 20000-20001" in out
    # the evaluations ran with evaluate's protocol on the held-out seeds: `vsgym evaluate
    # --model` of the best model there gives the same episodes (the algorithm from its record)
    summary = tmp_path / "best.json"
    argv = ["evaluate", "--env", ENV, "--model", str(run_dir / "best_model.zip"), "--episodes",
            "2", "--seed", str(EVAL_SEED), "--env-kwargs", "control=kinematic",
            "difficulty=0.3", "horizon=40", "--json", str(summary), "--out",
            str(tmp_path / "fig"), "--video", str(tmp_path / "first.gif")]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(summary.read_text())
    assert (doc["controller"], doc["algo"]) == ("model", "ppo")
    assert doc["success_rate"] == evaluations["best"]["success_rate"]
    assert doc["final_translation_error_m"]["median"] == pytest.approx(
        evaluations["best"]["median_final_translation_error_m"], rel=1e-9
    )
    assert (tmp_path / "fig" / "evaluate.png").is_file()
    assert (tmp_path / "first.gif").read_bytes()[:3] == b"GIF"
    # the return of each evaluation episode replays too
    from gymnasium.wrappers import RecordEpisodeStatistics
    from stable_baselines3 import PPO

    env = RecordEpisodeStatistics(make_env(ENV, **CHEAP))
    again = evaluate_model(PPO.load(run_dir / "best_model.zip"), env, 2, EVAL_SEED)
    env.close()
    assert again["episode_rewards"] == pytest.approx(evaluations["best"]["episode_rewards"])
    # a second run gets the next folder
    assert tiny_train(tmp_path, hp).run_dir.name == "vsgym-PinholeServo-v0_2"


def test_a_run_started_beside_another_takes_the_next_free_folder(tmp_path, tiny_ppo, monkeypatch):
    import importlib

    # vsgym.training.train, the attribute, is the function: the module by its name
    train_module = importlib.import_module("vsgym.training.train")
    real = train_module.make_env
    runs = tmp_path / "logs" / "ppo"
    meanwhile = []  # what a run started at the same time creates while this one checks its env

    def another_run_starts_meanwhile(env_id, **kwargs):
        for make in meanwhile:
            make()
        meanwhile.clear()
        return real(env_id, **kwargs)

    monkeypatch.setattr(train_module, "make_env", another_run_starts_meanwhile)
    taken = runs / "vsgym-PinholeServo-v0_1"
    meanwhile.append(lambda: taken.mkdir(parents=True))
    result = tiny_train(tmp_path, tiny_ppo, timesteps=64, final_episodes=0)
    assert result.run_dir.name == "vsgym-PinholeServo-v0_2"
    assert not any(taken.iterdir())  # the other run's folder is left alone
    # a folder given by name is never renumbered
    with pytest.raises(ValueError, match="exists already"):
        tiny_train(tmp_path, tiny_ppo, timesteps=64, run_dir=taken)
    # a file of the next run's name, made meanwhile: an error, not an endless renumbering
    meanwhile.append(lambda: (runs / "vsgym-PinholeServo-v0_3").write_text("not a run"))
    with pytest.raises(ValueError, match="v0_3' exists already"):
        tiny_train(tmp_path, tiny_ppo, timesteps=64)


class Kill(BaseCallback):
    """Crash training after ``at`` steps, like a killed process (no clean-up)."""

    def __init__(self, at, error=RuntimeError):
        super().__init__()
        self.at, self.error = at, error

    def _on_step(self):
        if self.num_timesteps >= self.at:
            raise self.error("killed")
        return True


def test_killed_run_resumes_from_its_last_checkpoint(tmp_path, tiny_ppo):
    hp = tiny_ppo
    with pytest.raises(RuntimeError, match="killed"):
        tiny_train(tmp_path, hp, timesteps=256, callbacks=[Kill(100)])
    run_dir = tmp_path / "logs" / "ppo" / "vsgym-PinholeServo-v0_1"
    assert latest_checkpoint(run_dir)[0] == 64 and not (run_dir / "model.zip").exists()
    events_before = event_files(run_dir)
    result = train(ENV, "ppo", timesteps=192, log_folder=tmp_path / "logs", resume=True,
                   eval_freq=64, eval_episodes=2, save_freq=64)  # fmt: skip
    assert result.run_dir == run_dir
    assert result.resumed_from.name == "model_64_steps.zip"
    assert result.num_timesteps == result.model.num_timesteps == 192
    assert [p.name for p in (tmp_path / "logs" / "ppo").iterdir()] == [run_dir.name]
    events_after = event_files(run_dir)
    assert set(events_before) < set(events_after)  # same folder, old events kept
    assert {p.parent for p in events_after} == {run_dir / "tensorboard" / "PPO_1"}
    assert latest_checkpoint(run_dir)[0] == 192 and (run_dir / "model.zip").is_file()
    assert (run_dir / "args-resume-1.yml").is_file()
    assert len((run_dir / "command.txt").read_text().splitlines()) == 2
    assert yaml.safe_load((run_dir / "config.yml").read_text())["n_timesteps"] == 192
    evals = json.loads((run_dir / "evaluations.json").read_text())["evaluations"]
    assert [e["timesteps"] for e in evals][-1] == 192
    # the monitor log keeps the episodes of both segments
    monitor = (run_dir / "monitor" / "0.monitor.csv").read_text().splitlines()
    assert len(monitor) > 2 + 192 // CHEAP["horizon"] - 1


def test_sigkilled_process_resumes_from_its_last_checkpoint(tmp_path, tiny_ppo):
    import os
    import signal
    import subprocess
    import sys
    import time

    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "vsgym.cli", "train", "--env", ENV, "--algo", "ppo",
           "--timesteps", "100000", "--log-folder", str(logs), "--hyperparams",
           str(tiny_ppo), "--env-kwargs", "control=kinematic", "horizon=40",
           "--save-freq", "64", "--eval-freq", "100000", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    run_dir = logs / "ppo" / "vsgym-PinholeServo-v0_1"
    deadline = time.monotonic() + 60
    try:
        while latest_checkpoint(run_dir) is None or latest_checkpoint(run_dir)[0] < 128:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no checkpoint within 60 s"
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    steps = latest_checkpoint(run_dir)[0]
    with pytest.raises(ValueError, match=r"eval_freq=64 \(the run has 100000\)"):
        train(ENV, "ppo", timesteps=steps + 64, log_folder=logs, resume=True, eval_freq=64)
    result = train(ENV, "ppo", timesteps=steps + 64, log_folder=logs, resume=True)
    assert result.resumed_from.name == f"model_{steps}_steps.zip"
    assert result.num_timesteps == steps + 64 and result.run_dir == run_dir
    assert len({p.parent for p in event_files(run_dir)}) == 1


def test_ctrl_c_saves_a_checkpoint_to_resume_from(tmp_path, tiny_ppo):
    with pytest.raises(KeyboardInterrupt):
        ctrl_c = Kill(100, KeyboardInterrupt)
        tiny_train(tmp_path, tiny_ppo, timesteps=256, callbacks=[ctrl_c])
    run_dir = tmp_path / "logs" / "ppo" / "vsgym-PinholeServo-v0_1"
    assert latest_checkpoint(run_dir)[0] == 100
    result = train(ENV, "ppo", log_folder=tmp_path / "logs", resume=True)  # the recorded ones
    assert result.resumed_from.name == "model_100_steps.zip" and result.num_timesteps >= 256
    resumed = yaml.safe_load((run_dir / "args-resume-1.yml").read_text())
    assert (resumed["eval_freq"], resumed["eval_episodes"], resumed["save_freq"]) == (64, 2, 64)


def test_tiny_tqc_run_resumes_and_evaluates(tmp_path, tiny, capsys):
    import shutil

    from vsgym.training.algorithms import algorithm_from_zip

    hp = tiny(TINY_SAC.replace("net_arch: [16, 16]", "net_arch: [16, 16], n_quantiles: 5"))
    first = tiny_train(tmp_path, hp, algo="tqc", timesteps=48, save_freq=32, eval_freq=48,
                       eval_episodes=1)  # fmt: skip
    assert type(first.model).__name__ == "TQC" and first.run_dir.parent.name == "tqc"
    result = train(ENV, "TQC", timesteps=80, log_folder=tmp_path / "logs", resume=True,
                   eval_freq=48, eval_episodes=1, save_freq=32)  # fmt: skip
    assert result.run_dir == first.run_dir and result.num_timesteps == 80
    assert result.model.replay_buffer.size() == 80  # 48 reloaded + 32 new transitions
    bare = tmp_path / "bare.zip"  # no record, no run folder: the zip's data tells TQC
    shutil.copy(result.run_dir / "model.zip", bare)
    assert algorithm_from_zip(bare) == "tqc"
    argv = ["evaluate", "--env", ENV, "--model", str(bare), "--episodes", "1",
            "--env-kwargs", "control=kinematic", "horizon=5"]  # fmt: skip
    assert main(argv) == 0
    assert f"model: {bare} (tqc)" in capsys.readouterr().out


def _vec_normalize(path):
    import pickle

    with open(path, "rb") as fh:
        return pickle.load(fh)


def test_normalized_run_saves_its_statistics_in_every_model(tmp_path, tiny_ppo, capsys):
    """normalize: true (VecNormalize): evaluations, evaluate --model, enjoy and resume agree."""
    from vsgym.training.agents import embedded_normalization, load_agent
    from vsgym.training.algorithms import load_normalization, normalization_file

    first = tiny_train(tmp_path, tiny_ppo, timesteps=128, overrides={"normalize": True})
    run_dir = first.run_dir
    assert yaml.safe_load((run_dir / "config.yml").read_text())["normalize"] is True
    for name in ("best_model.zip", "model.zip", "checkpoints/model_64_steps.zip"):
        assert embedded_normalization(run_dir / name) is not None, name  # in the zip
        assert normalization_file(run_dir / name).is_file(), name  # the whole state, for resume
    vec = _vec_normalize(normalization_file(run_dir / "model.zip"))
    assert vec.obs_rms.count > 128  # the training statistics
    norm = load_normalization(run_dir / "model.zip")
    np.testing.assert_array_equal(norm.mean, vec.obs_rms.mean)
    np.testing.assert_array_equal(norm.var, vec.obs_rms.var)
    assert load_normalization(tmp_path / "elsewhere.zip") is None
    # vsgym evaluate normalizes as the evaluations did: the same episodes
    best = json.loads((run_dir / "evaluations.json").read_text())["best"]
    out = tmp_path / "best.json"
    kwargs = [f"{k}={v}" for k, v in CHEAP.items()]
    argv = ["evaluate", "--env", ENV, "--model", str(run_dir / "best_model.zip"), "--episodes",
            "2", "--seed", str(EVAL_SEED), "--env-kwargs", *kwargs, "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert json.loads(out.read_text())["final_translation_error_m"]["median"] == pytest.approx(
        best["median_final_translation_error_m"], rel=1e-9
    )
    # so does load_agent, with the zip alone (statistics pickle removed)
    alone = tmp_path / "alone.zip"
    alone.write_bytes((run_dir / "best_model.zip").read_bytes())
    agent = load_agent(alone)
    assert agent.normalization is not None and agent.env_id is None  # no record beside it
    # rl-zoo3's enjoy finds the best model's statistics in its layout and uses them
    zoo = run_dir / "vsgym-PinholeServo-v0"
    assert (zoo / "vecnormalize.pkl").read_bytes() == normalization_file(
        run_dir / "best_model.zip"
    ).read_bytes()
    cmd = [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", ENV, "-f",
           str(tmp_path / "logs"), "--exp-id", "1", "--load-best", "-n", "5", "--no-render",
           "--gym-packages", "vsgym.envs", "--device", "cpu"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Loading running average" in proc.stdout
    # a resumed run goes on with the checkpoint's statistics
    result = train(ENV, "ppo", timesteps=192, log_folder=tmp_path / "logs", resume=True,
                   eval_freq=64, eval_episodes=2, save_freq=64)  # fmt: skip
    assert result.model.get_vec_normalize_env() is not None
    ckpt = run_dir / "checkpoints" / "model_192_steps.zip"
    count = _vec_normalize(normalization_file(ckpt)).obs_rms.count
    assert count == pytest.approx(vec.obs_rms.count + 1 + 64)  # its first reset, 64 steps


def test_sac_resume_reloads_the_replay_buffer(tmp_path, tiny):
    hp = tiny(TINY_SAC)
    first = tiny_train(tmp_path, hp, algo="sac", timesteps=48, save_freq=32, eval_freq=48)
    assert first.model.replay_buffer.size() == 48
    assert (first.run_dir / "checkpoints" / "model_replay_buffer_48_steps.pkl").is_file()
    result = train(ENV, "sac", timesteps=80, log_folder=tmp_path / "logs", resume=True,
                   eval_freq=48, save_freq=32)  # fmt: skip
    assert result.run_dir == first.run_dir and result.num_timesteps == 80
    assert result.model.replay_buffer.size() == 80  # 48 reloaded + 32 new transitions


def test_bad_arguments_raise_naming_the_value(tmp_path, tiny_ppo):
    hp = tiny_ppo
    with pytest.raises(ValueError, match="vsgym/Nope-v0"):
        train("vsgym/Nope-v0", "ppo", log_folder=tmp_path)
    with pytest.raises(ValueError, match="dqn"):
        train(ENV, "dqn", log_folder=tmp_path)
    with pytest.raises(ValueError, match="timesteps"):
        train(ENV, "ppo", timesteps=0, log_folder=tmp_path)
    with pytest.raises(ValueError, match="eval_episodes"):
        train(ENV, "ppo", eval_episodes=-1, log_folder=tmp_path)
    with pytest.raises(ValueError, match="no run"):
        train(ENV, "ppo", log_folder=tmp_path, resume=True)
    with pytest.raises(ValueError, match="seed"):
        train(ENV, "ppo", log_folder=tmp_path, seed=EVAL_SEED, hyperparams=hp)
    with pytest.raises(ValueError, match="difficulty"):  # the env's own check
        train(ENV, "ppo", log_folder=tmp_path, env_kwargs={"difficulty": -1}, hyperparams=hp)
    assert not (tmp_path / "ppo").exists()  # nothing written by a refused run
    tiny_train(tmp_path, hp, timesteps=64)
    with pytest.raises(ValueError, match="n_envs"):
        train(ENV, "ppo", log_folder=tmp_path / "logs", resume=True, n_envs=2)
    run_dir = tmp_path / "logs" / "ppo" / "vsgym-PinholeServo-v0_1"
    with pytest.raises(ValueError, match="algo='sac'"):  # a run folder of another algo
        train(ENV, "sac", log_folder=tmp_path / "logs", resume=run_dir)
    with pytest.raises(ValueError, match="timesteps 64"):
        train(ENV, "ppo", log_folder=tmp_path / "logs", resume=True, timesteps=64)
    (tmp_path / "logs/ppo/vsgym-PinholeServo-v0_1/checkpoints/model_64_steps.zip").unlink()
    with pytest.raises(ValueError, match="no checkpoint"):
        train(ENV, "ppo", log_folder=tmp_path / "logs", resume=True)


def test_train_command_refuses_bad_arguments_with_exit_2(tmp_path, capsys, tiny_ppo):
    logs = tmp_path / "logs"
    base = ["train", "--env", ENV, "--log-folder", str(logs), "--hyperparams", str(tiny_ppo)]
    cases = {
        "not trained here": ["--algo", "a2c"],  # an evaluated-only algorithm
        "algo must be one of ppo, sac, tqc": ["--algo", "dqn"],
        "one value per key": ["--algo", "ppo", "--set", "gamma=0.9,0.99"],
        "unknown hyperparameters lerning_rate": ["--algo", "ppo", "--set", "lerning_rate=1"],
        "n_steps must be a positive integer": ["--algo", "ppo", "--set", "n_steps=0"],
        "names a key twice": ["--algo", "ppo", "--set", "gamma=0.9", "--set", "gamma=0.8"],
        "--final-episodes must be >= 0": ["--algo", "ppo", "--final-episodes", "-1"],
        "env must be one of": ["--algo", "ppo", "--env", "vsgym/Nope-v0"],
    }
    for message, words in cases.items():
        with pytest.raises(SystemExit) as exc:
            main(base + words)
        assert exc.value.code == 2, message
        assert message in capsys.readouterr().err
    assert not logs.exists() or not any(logs.iterdir())  # no run folder started


# -- a real learning check ---------------------------------------------------------------------


def test_the_wheel_ships_the_hyperparameter_files(tmp_path):
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(root)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = tmp_path.glob("vsgym-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for algo in ALGOS:
        assert f"vsgym/training/hyperparams/{algo}.yml" in names


def test_tiny_residual_run_saves_loads_and_keeps_the_base(tmp_path, tiny_ppo):
    """A run on a variant id trains gym.make(id); the comparison finds the id's arguments."""
    import shutil

    from gymnasium import spec as gym_spec
    from stable_baselines3 import PPO

    from vsgym.envs import RESIDUAL_ENV_ID, RESIDUAL_ERROR_GAIN_ID
    from vsgym.training.compare import load_policy_spec

    result = train(
        RESIDUAL_ERROR_GAIN_ID,
        "ppo",
        timesteps=128,
        log_folder=tmp_path / "logs",
        hyperparams=tiny_ppo,
        env_kwargs={"horizon": 40},
        eval_freq=64,
        eval_episodes=1,
        save_freq=128,
    )
    env = make_env(RESIDUAL_ERROR_GAIN_ID, horizon=40)
    model = PPO.load(result.run_dir / "model.zip", env=env, device="cpu")  # 49 observations
    obs, info = env.reset(seed=2)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action) and np.all(np.isfinite(action))
    # whatever it learnt, a zero correction is the base controller's twist
    base = info["base_action"]
    _, _, _, _, info = env.step(np.zeros(6))
    np.testing.assert_array_equal(info["applied_action"], base)
    env.close()
    registered = {k: gym_spec(RESIDUAL_ERROR_GAIN_ID).kwargs[k]
                  for k in ("base", "failure_penalty", "error_gain")}  # fmt: skip
    expected = {**registered, "horizon": 40}
    spec = load_policy_spec("residual", result.run_dir / "best_model.zip")  # its record
    assert spec.algo == "ppo" and spec.env_kwargs == expected
    for name in ("best_model.json", "model.json"):  # a run folder without records
        (result.run_dir / name).unlink()
    assert load_policy_spec("residual", result.run_dir / "best_model.zip").env_kwargs == expected
    other = tmp_path / "zoom"
    other.mkdir()
    shutil.copy(result.run_dir / "best_model.zip", other / "m.zip")
    (other / "m.json").write_text('{"env_id": "vsgym/ZoomControl-v0", "env_kwargs": {}}')
    with pytest.raises(ValueError, match=f"not on {RESIDUAL_ENV_ID} or a variant"):
        load_policy_spec("residual", other / "m.zip")


def test_resume_drops_the_logs_of_the_abandoned_stretch(tmp_path, tiny_ppo):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    # checkpoint at 64, evaluations at 32, 64 and 96, killed at 100 (no checkpoint there)
    with pytest.raises(RuntimeError, match="killed"):
        tiny_train(tmp_path, tiny_ppo, timesteps=256, eval_freq=32, callbacks=[Kill(100)])
    run_dir = tmp_path / "logs" / "ppo" / "vsgym-PinholeServo-v0_1"
    before = (run_dir / "monitor" / "0.monitor.csv").read_text().splitlines()
    lengths = [int(row.split(",")[1]) for row in before[2:]]
    assert sum(lengths) > 64  # episodes ended after the checkpoint: abandoned
    kept = [row for row, end in zip(before[2:], np.cumsum(lengths)) if end <= 64]
    result = train(ENV, "ppo", timesteps=192, log_folder=tmp_path / "logs", resume=True,
                   eval_freq=32, eval_episodes=2, save_freq=64)  # fmt: skip
    assert result.num_timesteps == 192
    monitor = (run_dir / "monitor" / "0.monitor.csv").read_text().splitlines()
    assert monitor[:2] == before[:2] and monitor[2 : 2 + len(kept)] == kept  # one header
    rows = [row.split(",") for row in monitor[2:]]
    assert len(rows) > len(kept)
    assert sum(int(r[1]) for r in rows) <= 192  # no abandoned step counted
    times = [float(r[2]) for r in rows]
    assert times == sorted(times)  # t goes on from the header's t_start
    evals = json.loads((run_dir / "evaluations.json").read_text())
    assert [e["timesteps"] for e in evals["evaluations"]] == [32, 64, 96, 128, 160, 192]
    assert evals["best"]["timesteps"] in (32, 64, 96, 128, 160, 192)
    board = EventAccumulator(str(run_dir / "tensorboard" / "PPO_1"))
    board.Reload()
    steps = [e.step for e in board.Scalars("eval/mean_reward")]
    assert steps == [32, 64, 96, 128, 160, 192]  # the abandoned 96 is purged, not doubled


def test_a_boolean_override_takes_yaml_spelling():
    config = make_config("ppo", {})
    assert apply_overrides(config, "ppo", {"normalize": "true"}).normalize is True
    assert apply_overrides(config, "ppo", {"normalize": "False"}).normalize is False
    with pytest.raises(ValueError, match="normalize"):
        apply_overrides(config, "ppo", {"normalize": "yes"})


def test_normalize_takes_rl_zoo3s_mapping():
    config = make_config("ppo", {"normalize": {"norm_obs": False, "epsilon": 1e-4}})
    assert config.normalize == {"norm_obs": False, "epsilon": 1e-4}
    with pytest.raises(ValueError, match="normalize"):
        make_config("ppo", {"normalize": {"clip_obs": 5.0}})
    shipped = load_hyperparams("ppo", "vsgym/PinholeServo-v0")
    assert shipped.normalize == {"epsilon": 1e-4}  # constant inputs scaled 100x at most


def test_training_cost_counts_the_monitor_episodes_else_the_record_steps(tmp_path):
    from vsgym.training.train import training_cost

    run = tmp_path / "run"
    (run / "monitor").mkdir(parents=True)
    header = '#{"t_start": 0.0, "env_id": "x"}\nr,l,t\n'
    (run / "monitor" / "0.monitor.csv").write_text(header + "1.0,16,0.1\n2.0,16,0.2\n")
    (run / "monitor" / "1.monitor.csv").write_text(header + "1.5,16,0.1\n")
    cost = training_cost(run / "best_model.zip")
    assert (cost["value"], cost["unit"], cost["what"]) == (3, "episodes", "training")
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    (shipped / "agent.json").write_text(json.dumps({"budget_timesteps": 100_000}))
    assert training_cost(shipped / "agent.zip")["value"] == 100_000
    (shipped / "other.json").write_text(json.dumps({"timesteps_trained": 128}))
    assert training_cost(shipped / "other.zip")["unit"] == "timesteps"
    assert training_cost(shipped / "none.zip")["value"] is None


def test_a_killed_batched_run_keeps_logging_its_episodes_after_resume(tmp_path, tiny_ppo):
    """--vec batched: one monitor file of every sub-env, cut at the checkpoint's count."""
    with pytest.raises(RuntimeError, match="killed"):
        tiny_train(tmp_path, tiny_ppo, timesteps=512, vec="batched", n_envs=4, eval_freq=10**6,
                   callbacks=[Kill(300)])  # fmt: skip
    run_dir = tmp_path / "logs" / "ppo" / "vsgym-PinholeServo-v0_1"
    steps = latest_checkpoint(run_dir)[0]
    counts = run_dir / "checkpoints" / f"model_{steps}_steps.monitor.json"
    counted = json.loads(counts.read_text())
    before = (run_dir / "monitor" / "batched.monitor.csv").read_text().splitlines()
    assert len(before) - 2 >= counted["batched.monitor.csv"]  # rows after it: abandoned
    result = train(ENV, "ppo", timesteps=768, log_folder=tmp_path / "logs", resume=True)
    assert result.num_timesteps >= 768
    after = (run_dir / "monitor" / "batched.monitor.csv").read_text().splitlines()
    kept = before[: 2 + counted["batched.monitor.csv"]]
    assert after[: len(kept)] == kept and sum(line.startswith("#") for line in after) == 1
    new_rows = after[len(kept):]
    assert sum(int(row.split(",")[1]) for row in new_rows) > (768 - steps) - 4 * CHEAP["horizon"]
    t = [float(row.split(",")[2]) for row in after[2:]]
    assert t == sorted(t)  # the wall-time column goes on from the first segment's start
