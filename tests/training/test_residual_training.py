"""The shipped residual and RL models: records, size, they load and run."""

import json

import numpy as np
import pytest
from stable_baselines3 import PPO

from vsgym.envs import RESIDUAL_ENV_ID
from vsgym.training.compare import SHIPPED_MODELS, load_policy_spec, shipped_model
from vsgym.training.train import make_env


@pytest.mark.parametrize("kind", sorted(SHIPPED_MODELS))
def test_shipped_models_load_and_run(kind):
    path = shipped_model(kind)
    assert path.stat().st_size < 2_000_000
    record = json.loads(path.with_suffix(".json").read_text())
    assert record["command"].startswith("vsgym train --env " + RESIDUAL_ENV_ID)
    assert record["timesteps"] > 0 and record["wall_time_s"] > 0
    spec = load_policy_spec(kind)
    assert spec.env_kwargs["base"] == ("none" if kind == "rl" else "points")
    model = PPO.load(path, device="cpu")
    env = make_env(RESIDUAL_ENV_ID, **spec.env_kwargs, max_episode_steps=30)
    obs, _ = env.reset(seed=0, options={"errors": {"focal": 0.0, "depth": 0.0}})
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, term, trunc, info = env.step(action)
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        done = term or trunc
    env.close()
