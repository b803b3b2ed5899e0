"""The residual env: zero correction is the base controller, checkers, fixed errors."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from vsgym.envs import RESIDUAL_ENV_ID
from vsgym.envs.policies import AnalyticPolicy
from vsgym.envs.task import failure_cost

ERRORS = {"focal": 0.3, "depth": [0.1, -0.1, -0.1, 0.1]}


@pytest.mark.parametrize("base", ["points", "sdelta", "invariant"])
def test_zero_action_is_exactly_the_base_controller(base):
    """Same seed and errors: the residual env with a zero action and the servo env driven
    by the analytic policy apply the same twists and see the same pixels, bit for bit."""
    target = "tahri6" if base == "invariant" else "square"
    env = gym.make(RESIDUAL_ENV_ID, base=base, target=target)
    servo = gym.make("vsgym/PinholeServo-v0", control="kinematic", target=target)
    policy = AnalyticPolicy(base)
    n = env.unwrapped.n_points
    errors = {"focal": 0.3, "depth": 0.1 * np.where(np.arange(n) % 2, 1.0, -1.0)}
    obs, info = env.reset(seed=4, options={"errors": errors})
    sobs, _ = servo.reset(seed=4, options={"errors": errors})
    policy.reset(servo)
    np.testing.assert_array_equal(
        env.unwrapped.nominal_model.depth_star, servo.unwrapped.nominal_model.depth_star
    )
    for _ in range(40):
        twist = policy(sobs)
        np.testing.assert_array_equal(info["base_action"], twist)
        obs, _, term, trunc, info = env.step(np.zeros(6))
        np.testing.assert_array_equal(info["applied_action"], twist)
        sobs, _, sterm, strunc, sinfo = servo.step(twist)
        np.testing.assert_array_equal(info["uv"], sinfo["uv"])
        assert (term, trunc) == (sterm, strunc)
        if term or trunc:
            break
    env.close()
    servo.close()


def test_correction_is_added_and_bounded():
    env = gym.make(RESIDUAL_ENV_ID, residual_scale=0.25)
    obs, info = env.reset(seed=0, options={"errors": ERRORS})
    a = np.array([1.0, -1.0, 0.5, 0.0, 3.0, -0.2])
    _, _, _, _, step = env.step(a)
    expected = np.clip(info["base_action"] + 0.25 * np.clip(a, -1, 1), -1, 1)
    np.testing.assert_allclose(step["applied_action"], expected, rtol=1e-6)
    # the observation carries the base action and the last applied action
    obs, _, _, _, step2 = env.step(np.zeros(6))
    fields = env.get_wrapper_attr("layout").unpack(obs)
    np.testing.assert_allclose(fields["base_action"], step2["base_action"])
    np.testing.assert_allclose(fields["applied_action"], step2["applied_action"])
    np.testing.assert_allclose(obs[-6:], step2["applied_action"])
    env.close()


def test_pure_rl_has_no_base():
    env = gym.make(RESIDUAL_ENV_ID, base="none", residual_scale=1.0)
    _, info = env.reset(seed=0)
    assert not np.any(info["base_action"])
    a = np.full(6, 0.3, dtype=np.float32)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["applied_action"], a)
    env.close()


def test_env_checkers_pass():
    for base in ("points", "none"):
        env = gym.make(RESIDUAL_ENV_ID, base=base)
        residual = env.env.env  # under OrderEnforcing, PassiveEnvChecker
        assert isinstance(residual, gym.Wrapper) and residual.unwrapped is env.unwrapped
        check_env(residual)
        sb3_check_env(residual, warn=True)
        env.close()


def test_bad_arguments_and_actions_raise():
    with pytest.raises(ValueError, match="base must be one of"):
        gym.make(RESIDUAL_ENV_ID, base="pid")
    with pytest.raises(ValueError, match="residual_scale"):
        gym.make(RESIDUAL_ENV_ID, residual_scale=0.0)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(RESIDUAL_ENV_ID, obs_mode="image")
    with pytest.raises(ValueError, match="depth_distribution"):
        gym.make(RESIDUAL_ENV_ID, depth_distribution="gauss")
    env = gym.make(RESIDUAL_ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    env.close()


def test_fixed_errors_define_the_nominal_model_and_keep_the_start():
    env = gym.make("vsgym/PinholeServo-v0", control="kinematic", focal_error=0.5)
    _, free = env.reset(seed=3)
    _, fixed = env.reset(seed=3, options={"errors": {"focal": -0.25, "depth": 0.1, "pp": 2.0}})
    u = env.unwrapped
    m = u.nominal_model
    assert m.camera.f == pytest.approx(u.camera0.f * 0.75)
    assert (m.camera.u0, m.camera.v0) == (u.camera0.u0 + 2.0, u.camera0.v0 + 2.0)
    np.testing.assert_allclose(m.depth_star, 0.3 * 1.1)  # the square is 0.3 m away
    np.testing.assert_array_equal(free["uv"], fixed["uv"])  # same start pose
    for bad, match in (
        ({"focal": -1.0}, "focal error"),
        ({"depth": [0.1, 0.2]}, "broadcast|depth"),
        ({"depth": -1.5}, "depth error"),
        ({"zoom": 0.1}, "error name"),
        ({"xi": 0.1}, "fisheye"),
    ):
        with pytest.raises(ValueError, match=match):
            env.reset(seed=0, options={"errors": bad})
    with pytest.raises(TypeError, match="dict"):
        env.reset(seed=0, options={"errors": 0.1})
    env.close()


def test_vertex_depth_errors_are_signed_vertices():
    env = gym.make(RESIDUAL_ENV_ID, depth_error=0.3, focal_error=0.0)
    env.reset(seed=0)
    u = env.unwrapped
    ratio = []
    for seed in range(10):
        env.reset(seed=seed)
        X = u.target.points  # at the goal every depth is 0.3 m (planar square)
        ratio.append(u.nominal_model.depth_star / 0.3 - 1)
    ratio = np.array(ratio)
    assert len(X) == 4
    np.testing.assert_allclose(np.abs(ratio), np.abs(ratio[:, :1]) * np.ones(4), atol=1e-12)
    assert np.abs(ratio).max() <= 0.3 and len({tuple(np.sign(r)) for r in ratio}) > 1
    env.reset(seed=5)
    again = u.nominal_model.depth_star / 0.3 - 1
    np.testing.assert_array_equal(again, ratio[5])
    env.close()


def test_failure_penalty_replaces_the_failure_term():
    env = gym.make(RESIDUAL_ENV_ID, base="none", residual_scale=1.0, failure_penalty=40.0)
    env.reset(seed=0)
    done = False
    while not done:  # full speed sideways: the target leaves the image
        _, reward, term, trunc, info = env.step(np.array([1.0, 0, 0, 0, 0, 0]))
        done = term or trunc
    assert info["end_reason"] in ("lost_features", "joint_limit")
    steps_left = env.unwrapped.task.horizon - env.unwrapped.steps
    assert info["reward_terms"]["failure"] == pytest.approx(-failure_cost(steps_left, 40.0))
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    env.close()


def test_error_gain_appends_the_amplified_feature_error():
    plain = gym.make(RESIDUAL_ENV_ID)
    gained = gym.make(RESIDUAL_ENV_ID, error_gain=50.0)
    obs, _ = plain.reset(seed=3)
    obs_g, _ = gained.reset(seed=3)
    n = plain.unwrapped.n_points
    assert obs_g.shape == (obs.shape[0] + 2 * n,) and gained.observation_space.contains(obs_g)
    np.testing.assert_array_equal(obs_g[: obs.shape[0]], obs)
    f = gained.get_wrapper_attr("layout").unpack(obs_g)
    assert "feature_error" not in plain.get_wrapper_attr("layout").names
    error = f["uv"] - f["uv_star"]  # current minus reference, scaled pixels
    np.testing.assert_allclose(f["feature_error"], np.clip(50.0 * error, -10, 10), atol=1e-5)
    with pytest.raises(ValueError, match="error_gain"):
        gym.make(RESIDUAL_ENV_ID, error_gain=-1.0)
    plain.close()
    gained.close()
