"""Shipped models without glue: ``load_agent`` by name or path, scoring what evaluate scores."""

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import vsgym.envs  # noqa: F401
from vsgym.cli import main
from vsgym.envs.evaluation import evaluate_policy, run_episode
from vsgym.envs.policies import ModelPolicy
from vsgym.training.agents import (
    NORMALIZATION_ENTRY,
    ObservationNormalization,
    embedded_normalization,
    load_agent,
    model_path,
    shipped_agents,
)
from vsgym.training.algorithms import load_normalization

SEEDS = 3  # held-out test seeds 20000+


def test_every_shipped_model_has_a_short_name_and_a_record():
    names = shipped_agents()
    assert {"pinhole-ppo", "fisheye-ppo", "zoom-ppo", "zoom-agent", "rl-ppo"} <= set(names)
    for name, path in names.items():
        assert path.is_file() and path.with_suffix(".json").is_file(), name
        assert model_path(name) == path


@pytest.mark.parametrize("name", ["pinhole-ppo", "zoom-agent"])
def test_a_loaded_agent_scores_what_vsgym_evaluate_scores(name, tmp_path):
    agent = load_agent(name)
    assert agent.env_id is not None and repr(agent).startswith("Agent(")
    env = gym.make(agent.env_id)
    plain = []
    for k in range(SEEDS):  # the docs' loop, in plain Python
        obs, info = env.reset(seed=20000 + k)
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.predict(obs))
            done = terminated or truncated
        plain.append(bool(info["is_success"]))
    env.close()
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--model", name, "--episodes", str(SEEDS), "--seed", "20000",
            "--json", str(out)]  # fmt: skip
    assert main(argv) == 0  # the env is the record's
    doc = json.loads(out.read_text())
    assert doc["env"] == agent.env_id
    assert doc["episode_success"] == plain
    assert any(plain)  # not a vacuous match of failures


def test_the_normalization_is_the_models_and_it_matters():
    agent = load_agent("pinhole-ppo")
    assert agent.normalization is not None  # stored in the zip, no pickle beside it
    env = gym.make(agent.env_id)
    obs, _ = env.reset(seed=20000)
    raw = agent.model.predict(obs, deterministic=True)[0]  # PPO.load alone: no statistics
    assert not np.allclose(agent.predict(obs), raw)
    # the ModelPolicy of vsgym evaluate acts the same, bit for bit
    policy = ModelPolicy(agent.path)
    policy.reset(env)
    np.testing.assert_array_equal(policy(obs), agent.predict(obs))
    env.close()


def test_the_stored_statistics_equal_sb3s_vec_normalize(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("vsgym/PinholeServo-v0")]), epsilon=1e-4)
    rng = np.random.default_rng(0)
    venv.obs_rms.mean = rng.normal(size=venv.obs_rms.mean.shape)
    venv.obs_rms.var = rng.uniform(0, 2, venv.obs_rms.var.shape)
    ours = ObservationNormalization.of_vec_normalize(venv)
    back = ObservationNormalization.from_json(json.loads(json.dumps(ours.to_json())), "x")
    for _ in range(50):
        obs = (rng.normal(size=venv.obs_rms.mean.shape) * 20).astype(np.float32)
        np.testing.assert_array_equal(back.normalize(obs), venv.normalize_obs(obs))
    venv.close()


def test_an_older_model_with_a_pickle_beside_it_still_loads(tmp_path):
    # a run of an older vsgym: the statistics only in <stem>_vecnormalize.pkl
    src = model_path("pinhole-ppo")
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(old, "w") as b:
        for n in a.namelist():
            if n != NORMALIZATION_ENTRY:
                b.writestr(n, a.read(n))
    assert embedded_normalization(old) is None and load_normalization(old) is None

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    stats = embedded_normalization(src)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("vsgym/PinholeServo-v0")]), epsilon=1e-4)
    venv.obs_rms.mean, venv.obs_rms.var = stats.mean, stats.var
    venv.save(tmp_path / "old_vecnormalize.pkl")  # what older runs wrote
    venv.close()
    got = load_normalization(old)
    np.testing.assert_array_equal(got.mean, stats.mean)
    np.testing.assert_array_equal(got.var, stats.var)


def test_bad_names_and_bad_statistics_are_refused(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="shipped: .*pinhole-ppo"):
        load_agent("no-such-model")
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "--model", "no-such-model", "--episodes", "1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-model" in err[0] and "pinhole-ppo" in err[0]
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "--controller", "points", "--episodes", "1"])
    assert exit_.value.code == 2 and "--env is required" in capsys.readouterr().err
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(model_path("pinhole-ppo")) as a, zipfile.ZipFile(bad, "w") as b:
        for n in a.namelist():
            data = a.read(n)
            b.writestr(n, b'{"mean": [1], "var": [-1], "epsilon": 0, "clip": 1}'
                       if n == NORMALIZATION_ENTRY else data)  # fmt: skip
    with pytest.raises(ValueError, match="bad normalization statistics"):
        load_agent(bad)


def test_an_agent_is_a_policy_of_the_rollout_loop():
    agent = load_agent("fisheye-ppo")
    env = gym.make(agent.env_id)
    trace = run_episode(env, agent, 20000)
    env.close()
    result = evaluate_policy(agent.env_id, ModelPolicy(agent.path), 1, seed=20000)
    assert trace[-1]["is_success"] == result.episodes[0].success
