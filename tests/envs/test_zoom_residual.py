"""vsgym/ZoomTrackResidual-v0: a learned correction of the best tuned zoom rule."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vsgym.envs
from vsgym.envs import ZOOM_TRACK_ID, ZOOM_TRACK_RESIDUAL_ID
from vsgym.envs.evaluation import run_episode
from vsgym.envs.policies import ModelPolicy, ResidualZoomAgent, ZeroAction, make_policy
from vsgym.envs.zoom_control import OBSERVATION_NAMES
from vsgym.envs.zoom_residual import ZOOM_TRACK_RULES, best_tuned_rule

ID = ZOOM_TRACK_RESIDUAL_ID


def test_the_id_is_registered_on_zoom_track_and_listed():
    assert ID in vsgym.envs.ENV_IDS and ID in vsgym.envs.ZOOM_RESIDUAL_ENV_IDS
    assert gym.spec(ID).kwargs == gym.spec(ZOOM_TRACK_ID).kwargs  # the same zoom env


def test_the_default_rule_is_the_best_tuned_one_with_its_parameters():
    rules = json.loads(ZOOM_TRACK_RULES.read_text())["rules"]
    heuristic, margin = rules["heuristic-zoom"]["best"], rules["margin-zoom"]["best"]
    # both succeed on all their tuning episodes: the median error decides
    assert heuristic["success_rate"] == margin["success_rate"] == 1.0
    assert heuristic["median_translation_error_mm"] < margin["median_translation_error_mm"]
    assert best_tuned_rule() == ("heuristic-zoom", rules["heuristic-zoom"]["params"])
    env = gym.make(ID, horizon=5)
    residual = env.env.env.residual  # under OrderEnforcing, PassiveEnvChecker
    assert residual.base_rule == "heuristic-zoom"
    assert residual.rule_params == rules["heuristic-zoom"]["params"]
    env.close()


def _traces(residual_kwargs, seed, steps=30):
    """(rule on ZoomTrack-v0, zero action on the residual id): the infos of each step."""
    rule = residual_kwargs.get("base_rule", "heuristic-zoom")
    params = json.loads(ZOOM_TRACK_RULES.read_text())["rules"][rule]["params"]
    direct = gym.make(ZOOM_TRACK_ID, horizon=steps)
    residual = gym.make(ID, horizon=steps, **residual_kwargs)
    try:
        policy = make_policy(rule, ZOOM_TRACK_ID, policy_kwargs=params)
        zero = make_policy("zero", ID)
        return run_episode(direct, policy, seed), run_episode(residual, zero, seed)
    finally:
        direct.close()
        residual.close()


@pytest.mark.parametrize(
    "residual_kwargs, seed", [({}, 0), ({}, 7), ({"base_rule": "margin-zoom"}, 3)]
)
def test_the_zero_action_is_the_rule_bit_for_bit(residual_kwargs, seed):
    direct, residual = _traces(residual_kwargs, seed)
    assert len(direct) == len(residual) == 31
    np.testing.assert_array_equal([i["focal"] for i in direct], [i["focal"] for i in residual])
    final = residual[-1]
    for key, value in direct[-1].items():  # the same final info, NaN for NaN
        np.testing.assert_equal(final[key], value, err_msg=key)
    np.testing.assert_array_equal(final["applied_action"], residual[-2]["base_action"])


def test_observation_holds_the_rule_action_and_the_correction_moves_the_rate():
    env = gym.make(ID, horizon=10)
    obs, info = env.reset(seed=2)
    layout = env.env.env.layout
    assert layout.names == (*OBSERVATION_NAMES, "base_action")
    assert obs.shape == (13,) and env.observation_space.contains(obs)
    np.testing.assert_array_equal(layout.unpack(obs)["base_action"], info["base_action"])
    base = info["base_action"]
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    np.testing.assert_allclose(info["applied_action"], np.clip(base + 0.5, -1, 1), rtol=1e-6)
    env.close()


def test_gymnasium_and_sb3_env_checkers():
    # no motion blur here: the checker compares two step infos with == and the tuned rule
    # zooms in so fast at its first step of seed 123 that blurred points go undetected (NaN
    # pixels in info, never equal to themselves); the wrapper is the same with blur
    env = gym.make(ID, horizon=20, exposure=0.0)
    residual = env.env.env  # under OrderEnforcing, PassiveEnvChecker
    assert isinstance(residual, gym.Wrapper) and residual.unwrapped is env.unwrapped
    check_env(residual)
    sb3_check_env(residual, warn=True)
    env.close()


def test_bad_arguments_and_actions_raise():
    with pytest.raises(ValueError, match="base_rule must be one of heuristic-zoom.*'pid'"):
        gym.make(ID, base_rule="pid")
    for scale in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="residual_scale"):
            gym.make(ID, residual_scale=scale)
    with pytest.raises(ValueError, match="margins must satisfy"):
        gym.make(ID, base_rule="margin-zoom", rule_params={"out_margin": 0.3, "in_margin": 0.1})
    env = gym.make(ID, horizon=5)
    env.reset(seed=0)
    for bad in (np.array([np.nan]), np.array([np.inf])):
        with pytest.raises(ValueError, match="NaN or infinite"):
            env.step(bad)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        env.step(np.zeros(2))
    env.close()
    with pytest.raises(ValueError, match="residual-zoom needs"):
        make_policy("residual-zoom", ZOOM_TRACK_ID)
    assert isinstance(make_policy("zero", ID), ZeroAction)


def test_a_residual_zoom_model_trains_and_runs_in_the_zoom_study(tmp_path, tiny_ppo, capsys):
    """A few hundred steps; the model then runs on ZoomTrack-v0 as it ran on its own id."""
    from vsgym.cli import main
    from vsgym.training.train import train

    kwargs = {"horizon": 16, "max_episode_steps": 16, "residual_scale": 0.3}
    common = dict(log_folder=tmp_path / "logs", eval_freq=128, eval_episodes=1, save_freq=128)
    run = train(ID, "ppo", timesteps=128, env_kwargs=kwargs, hyperparams=tiny_ppo, **common)
    model = run.run_dir / "model.zip"
    agent = ResidualZoomAgent(model)
    assert agent.residual.residual_scale == 0.3 and agent.residual.base_rule == "heuristic-zoom"
    # on the zoom env itself, the same focal rates as the model on its residual env
    on_residual = run_episode(gym.make(ID, horizon=16, residual_scale=0.3), ModelPolicy(model), 5)
    on_zoom = run_episode(gym.make(ZOOM_TRACK_ID, horizon=16), agent, 5)
    np.testing.assert_array_equal([i["focal"] for i in on_zoom], [i["focal"] for i in on_residual])
    rates = [i["applied_action"][0] for i in on_residual[1:]]
    assert not np.array_equal(rates, [i["base_action"][0] for i in on_residual[:-1]])
    out = tmp_path / "study.json"
    argv = ["study", "zoom", "--env", ZOOM_TRACK_ID, "--policies", "zoom-to", "--zoom-to", "900"]
    argv += ["--episodes", "1", "--residual-model", str(model), "--json", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert [r["label"] for r in doc["rows"]] == ["zoom to f=900", "residual-zoom"]
    assert doc["residual_model"] == str(model) and doc["seeds"] == [20_000, 20_000]
    # a model of another env is refused before any episode
    with pytest.raises(ValueError, match="not on a residual zoom env"):
        ResidualZoomAgent(vsgym.envs.policies.ZOOM_AGENT_MODEL)
    with pytest.raises(SystemExit) as exc:
        main(["study", "zoom", "--env", ZOOM_TRACK_ID, "--policies", "residual-zoom"])
    assert exc.value.code == 2 and "--residual-model" in capsys.readouterr().err


def test_several_residual_models_are_rows_with_a_mean_and_std_and_a_cost(tmp_path, tiny_ppo):
    """Two tiny models (two training seeds): a row each, their summary, their cost."""
    from vsgym.cli import main
    from vsgym.training.train import train

    kwargs = {"horizon": 16, "max_episode_steps": 16, "residual_scale": 0.3}
    common = dict(log_folder=tmp_path / "logs", eval_freq=128, eval_episodes=1, save_freq=128)
    models = [
        train(
            ID, "ppo", timesteps=128, env_kwargs=kwargs, hyperparams=tiny_ppo, seed=s, **common
        ).run_dir
        / "model.zip"
        for s in (1, 2)
    ]
    out = tmp_path / "study.json"
    argv = ["study", "zoom", "--env", ZOOM_TRACK_ID, "--policies", "zoom-to", "--zoom-to", "900"]
    argv += ["--episodes", "2", "--residual-model", ",".join(map(str, models))]
    assert main(argv + ["--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert [r["label"] for r in rows] == ["zoom to f=900", "residual-zoom-1", "residual-zoom-2"]
    assert [r["model"] for r in rows[1:]] == [str(m) for m in models]
    assert doc["models"] == {"residual-zoom": [str(m) for m in models]}
    assert all(r["vs_reference"]["reference"] == "zoom to f=900" for r in rows)  # learned: never
    summary = doc["learned_summary"]["residual-zoom"]
    assert summary["labels"] == ["residual-zoom-1", "residual-zoom-2"]
    sr = [r["success_rate"] for r in rows[1:]]
    assert summary["success_rate"] == {"mean": np.mean(sr), "std": np.std(sr), "values": sr}
    medians = [r["final_translation_error_mm"]["median"] for r in rows[1:]]
    assert summary["median_final_translation_error_mm"]["std"] == pytest.approx(np.std(medians))
    assert summary["mcnemar_p"] == [r["vs_reference"]["mcnemar_p"] for r in rows[1:]]
    # cost: the training episodes of each run's monitor files; a rule as is costs nothing
    assert rows[0]["cost"]["value"] == 0
    for row, model in zip(rows[1:], models):
        episodes = sum(
            len(f.read_text().splitlines()) - 2 for f in (model.parent / "monitor").iterdir()
        )
        assert row["cost"]["unit"] == "episodes" and row["cost"]["value"] == episodes > 0
    with pytest.raises(SystemExit) as exc:  # the same model twice
        main(argv[:-1] + [f"{models[0]},{models[0]}"])
    assert exc.value.code == 2


@pytest.mark.parametrize(
    "name, candidates, episodes",
    [("zoom_track_rules_matched.json", 16, 20), ("zoom_track_rules_8x40.json", 8, 40)],
)
def test_the_rules_tuned_with_the_agents_budget_are_valid_tuned_rules(name, candidates, episodes):
    from vsgym.envs.zoom_residual import ZOOM_TRACK_RULES, best_tuned_rule

    matched = ZOOM_TRACK_RULES.with_name(name)
    doc = json.loads(matched.read_text(encoding="utf-8"))
    assert doc["env"] == ZOOM_TRACK_ID
    # every rule tuned on candidates x training episodes = 320, near the agents' 300-500
    for rule in ("heuristic-zoom", "tordoff-murray", "margin-zoom"):
        r = doc["rules"][rule]
        assert r["budget_episodes"] == candidates * episodes == 320
        assert len(r["candidates"]) == candidates
    name, params = best_tuned_rule(matched)
    assert name in doc["rules"] and params == doc["rules"][name]["params"]
