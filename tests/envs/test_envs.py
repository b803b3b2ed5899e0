"""Invariants over every registered env id (dm_control / ManiSkill style)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vsgym.envs
from vsgym.envs import (
    ENV_IDS,
    RESIDUAL_ENV_ID,
    SERVO_ENV_IDS,
    TRUE_SYSTEM_ENV_IDS,
    ZOOM_ENV_IDS,
    ZOOM_RESIDUAL_ENV_IDS,
)
from vsgym.envs.policies import AnalyticPolicy
from vsgym.envs.servo_env import env_parts

FAST = {"control": "kinematic"}


# zoom ids: test_zoom_*.py
@pytest.fixture(params=SERVO_ENV_IDS + (RESIDUAL_ENV_ID,) + TRUE_SYSTEM_ENV_IDS)
def env_id(request):
    return request.param


@pytest.fixture(params=SERVO_ENV_IDS)
def servo_id(request):
    return request.param


def test_ids_end_their_episodes_at_their_own_horizon():
    servo = {
        "vsgym/PinholeServo-v0",
        "vsgym/ZoomServo-v0",
        "vsgym/FisheyeServo-v0",
        "vsgym/PinholeServoHard-v0",
        "vsgym/PinholeTrackServo-v0",
    }
    assert set(SERVO_ENV_IDS) == servo
    zoom = ZOOM_ENV_IDS + ZOOM_RESIDUAL_ENV_IDS
    assert ENV_IDS == SERVO_ENV_IDS + (RESIDUAL_ENV_ID,) + zoom + TRUE_SYSTEM_ENV_IDS
    for eid in ENV_IDS:  # no registered time limit that could disagree with the horizon
        assert gym.spec(eid).max_episode_steps is None
    for eid in SERVO_ENV_IDS + (RESIDUAL_ENV_ID,) + TRUE_SYSTEM_ENV_IDS:
        assert env_parts(eid)[1].horizon == vsgym.envs.MAX_EPISODE_STEPS
    for eid in zoom:
        assert env_parts(eid)[1].horizon == vsgym.envs.ZOOM_CONTROL_HORIZON


def test_a_static_servo_episode_is_truncated_at_its_horizon():
    env = gym.make("vsgym/PinholeServo-v0", horizon=5, control="kinematic")
    env.reset(seed=0)
    ends = [env.step(np.zeros(6))[2:4] for _ in range(5)]
    assert ends == [(False, False)] * 4 + [(False, True)]
    env.close()


@pytest.mark.parametrize("obs_mode", ["features", "image", "dict"])
def test_gymnasium_env_checker(servo_id, obs_mode):
    env = gym.make(servo_id, obs_mode=obs_mode, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("obs_mode", ["features", "image", "dict"])
def test_sb3_env_checker(servo_id, obs_mode):
    env = gym.make(servo_id, obs_mode=obs_mode)
    sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_detected_features_match_the_projection():
    """At the goal, blob centroids on the rendered image agree with the exact projection."""
    for env_id in ("vsgym/PinholeServo-v0", "vsgym/FisheyeServo-v0"):
        env = gym.make(env_id, feature_source="detected", obs_mode="dict")
        obs, info = env.reset(seed=1)
        u = env.unwrapped
        exact, _ = u.camera.project(u.sensor.points_in_camera(u.camera_pose))
        assert info["visible_count"] == u.n_points
        assert np.abs(info["uv"] - exact).max() < 1.5
        assert obs["image"].shape == (u.camera.height, u.camera.width, 3)
        env.close()


def test_observations_in_space_and_reward_terms(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for _ in range(15):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        for key in (
            "pose_error_m",
            "rotation_error_deg",
            "feature_error",
            "visible_count",
            "lost_points",
            "end_reason",
        ):
            assert key in info
        if term or trunc:
            break
    env.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(env_id, bad):
    env = gym.make(env_id)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[2] = bad
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(action)
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(3))
    env.close()


def test_same_seed_same_episode(env_id):
    rollouts = []
    for _ in range(2):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=11)
        actions = np.random.default_rng(0).uniform(-0.3, 0.3, (10,) + env.action_space.shape)
        trace = [obs]
        for a in actions:
            trace.append(env.step(a.astype(np.float32))[0])
        rollouts.append(np.array(trace))
        env.close()
    np.testing.assert_array_equal(rollouts[0], rollouts[1])


def test_async_vector_env_steps():
    envs = gym.make_vec("vsgym/PinholeServo-v0", num_envs=2, vectorization_mode="async")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 21)
    obs, rew, term, trunc, info = envs.step(np.zeros((2, 6), dtype=np.float32))
    assert obs.shape == (2, 21) and rew.shape == (2,)
    envs.close()


def test_bad_arguments():
    with pytest.raises(ValueError, match="obs_mode must be one of"):
        gym.make("vsgym/PinholeServo-v0", obs_mode="pixels")
    with pytest.raises(ValueError, match="zoom is available for the pinhole camera only"):
        gym.make("vsgym/FisheyeServo-v0", zoom=True)
    with pytest.raises(ValueError, match="target must be one of"):
        gym.make("vsgym/PinholeServo-v0", target="cube")


def test_close_twice():
    env = gym.make("vsgym/PinholeServo-v0")
    env.close()
    env.close()


def test_nominal_model_carries_the_calibration_errors():
    env = gym.make(
        "vsgym/FisheyeServo-v0", focal_error=0.2, pp_error=10.0, xi_error=0.1, depth_error=0.1
    )
    env.reset(seed=5)
    u = env.unwrapped
    m = u.nominal_model
    true = u.camera0
    assert m.camera.f != true.f and abs(m.camera.f / true.f - 1) <= 0.2
    assert abs(m.camera.u0 - true.u0) <= 10 and abs(m.camera.xi - true.xi) <= 0.1
    env.reset(seed=6)
    assert u.nominal_model.camera.f != m.camera.f  # drawn anew each episode
    env.close()


@pytest.mark.parametrize(
    "env_id, controller",
    [
        ("vsgym/FisheyeServo-v0", "sdelta"),
        ("vsgym/PinholeServo-v0", "points"),
    ],
)
def test_analytic_controllers_reach_the_goal(env_id, controller):
    env = gym.make(env_id, **FAST)
    policy = AnalyticPolicy(controller)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        policy.reset(env)
        for _ in range(300):
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        assert info["end_reason"] == "success", (seed, info)
    env.close()


def test_zero_twist_keeps_the_camera_still():
    env = gym.make("vsgym/PinholeServo-v0")
    obs, info = env.reset(seed=2)
    for _ in range(5):
        obs2, *_, info2 = env.step(np.zeros(6, dtype=np.float32))
    assert info2["pose_error_m"] == pytest.approx(info["pose_error_m"], abs=2e-4)
    env.close()


def test_evaluate_command_writes_summary_figure_and_video(tmp_path, capsys):
    import json

    from vsgym.cli import main

    js, out, video = tmp_path / "e.json", tmp_path / "fig", tmp_path / "v.gif"
    argv = [
        "evaluate",
        "--env",
        "vsgym/PinholeServo-v0",
        "--controller",
        "sdelta",
        "--episodes",
        "2",
        "--seed",
        "0",
        "--env-kwargs",
        "control='kinematic'",
        "difficulty=0.3",
        "--json",
        str(js),
        "--out",
        str(out),
        "--video",
        str(video),
    ]
    assert main(argv) == 0
    data = json.loads(js.read_text())
    assert data["episodes"] == 2 and data["success_rate"] == 1.0
    assert data["env_kwargs"] == {"control": "kinematic", "difficulty": 0.3}
    assert data["steps_to_converge"]["median"] > 10
    assert (out / "evaluate.png").read_bytes()[:4] == b"\x89PNG"
    assert video.read_bytes()[:3] == b"GIF"
    assert "success 100.0 %" in capsys.readouterr().out


def test_evaluate_rejects_unknown_env_and_controller(capsys):
    from vsgym.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--env", "vsgym/Nope-v0"])
    assert exc.value.code == 2 and "--env must be one of" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--env", "vsgym/PinholeServo-v0", "--controller", "lines"])
    assert "controller must be one of" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("view", "size", "shape"),
    [
        ("camera", (None, None), (128, 128, 3)),
        ("camera", (160, None), (160, 160, 3)),
        ("outside", (None, None), (480, 480, 3)),
        ("side_by_side", (None, None), (480, 608, 3)),
        ("side_by_side", (560, 240), (240, 560, 3)),
    ],
)
def test_render_view_and_size(view, size, shape):
    env = gym.make(
        "vsgym/PinholeServo-v0", render_mode="rgb_array", render_view=view,
        render_width=size[0], render_height=size[1], **FAST,
    )  # fmt: skip
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == shape and frame.dtype == np.uint8
    assert frame.std() > 5  # a real scene, not a blank image
    if view == "outside":  # the arm moves in the outside view
        for _ in range(20):
            env.step(np.array([1.0, 0, 0, 0, 0, 0]))
        assert np.abs(env.render().astype(int) - frame).mean() > 0.5
    env.close()


def test_bad_render_arguments_raise():
    with pytest.raises(ValueError, match="render_view"):
        gym.make("vsgym/PinholeServo-v0", render_view="top")
    with pytest.raises(ValueError, match="render_width"):
        gym.make("vsgym/PinholeServo-v0", render_width=0)
