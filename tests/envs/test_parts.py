"""The env parts: layouts, sensor, tasks (moving target), copies, dropped envs, options."""

import copy
import gc
import pickle

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

import vsgym.envs
from vsgym.envs import (
    ENV_IDS,
    RESIDUAL_ENV_ID,
    SERVO_ENV_IDS,
    TRACK_ENV_ID,
    ZOOM_CONTROL_ID,
    ZOOM_TRACK_ID,
)
from vsgym.envs.layout import ObservationLayout, scaled_pixels
from vsgym.envs.policies import AnalyticPolicy
from vsgym.envs.sensor import SensorConfig
from vsgym.envs.servo_env import ServoEnv, env_parts
from vsgym.envs.wrappers import ResizeImage

FAST = {"control": "kinematic"}


def _layout(env):
    return env.get_wrapper_attr("layout")


@pytest.mark.parametrize("obs_mode", ["features", "dict"])
@pytest.mark.parametrize("env_id", SERVO_ENV_IDS)
def test_servo_layout_round_trip(env_id, obs_mode):
    env = gym.make(env_id, obs_mode=obs_mode, **FAST)
    obs, info = env.reset(seed=2)
    layout = _layout(env)
    f = layout.unpack(obs)
    feats = obs["features"] if obs_mode == "dict" else obs
    np.testing.assert_array_equal(layout.pack(**f), feats)
    u = env.unwrapped
    cam = u.camera
    assert f["uv"].shape == (u.n_points, 2) and f["visible"].shape == (u.n_points,)
    expected = scaled_pixels(info["uv"], np.ones(u.n_points, bool), cam.width, cam.height)
    np.testing.assert_allclose(f["uv"], expected, atol=1e-6)
    np.testing.assert_array_equal(f["visible"], 1.0)
    if obs_mode == "dict":
        assert obs["image"].shape == (cam.height, cam.width, 3)
    env.close()


@pytest.mark.parametrize("env_id", [RESIDUAL_ENV_ID, ZOOM_CONTROL_ID, ZOOM_TRACK_ID])
def test_other_layouts_round_trip(env_id):
    env = gym.make(env_id, detection="fast") if env_id == ZOOM_CONTROL_ID else gym.make(env_id)
    obs, _ = env.reset(seed=1)
    obs, *_, info = env.step(np.full(env.action_space.shape, 0.2, dtype=np.float32))
    layout = _layout(env)
    assert layout.size == env.observation_space.shape[0]
    f = layout.unpack(obs)
    np.testing.assert_array_equal(layout.pack(**f), obs)
    if env_id == RESIDUAL_ENV_ID:
        np.testing.assert_array_equal(f["applied_action"], info["applied_action"])
        np.testing.assert_array_equal(f["base_action"], info["base_action"])
    else:
        assert layout.names == vsgym.envs.zoom_control.OBSERVATION_NAMES
        assert f["last_zoom_rate"] == pytest.approx(0.2)
    env.close()


def test_layout_refuses_wrong_fields_and_sizes():
    layout = ObservationLayout((("a", (2,)), ("b", ())))
    np.testing.assert_array_equal(layout.pack(a=[1, 2], b=3), [1, 2, 3])
    with pytest.raises(ValueError, match="missing"):
        layout.pack(a=[1, 2])
    with pytest.raises(ValueError, match="needs 2 values"):
        layout.pack(a=[1], b=3)
    with pytest.raises(ValueError, match="shape"):
        layout.unpack(np.zeros(4))
    with pytest.raises(ValueError, match="unique"):
        ObservationLayout((("a", ()), ("a", ())))


def test_env_parts_need_no_client():
    before = _connected()
    for env_id in ENV_IDS:
        sensor, task = env_parts(env_id)
        env = gym.make(env_id)
        assert sensor.camera() == env.unwrapped.camera0
        np.testing.assert_array_equal(task.target.points, env.unwrapped.target.points)
        env.close()
    assert _connected() == before
    sensor, _ = env_parts(RESIDUAL_ENV_ID, image_size=(64, 48))
    assert (sensor.camera().width, sensor.camera().height) == (64, 48)
    with pytest.raises(TypeError, match="difficuly"):
        env_parts("vsgym/PinholeServo-v0", difficuly=0.3)
    with pytest.raises(ValueError, match="target_turn_time=1.0 needs a moving target"):
        env_parts("vsgym/PinholeServo-v0", target_turn_time=1.0)
    assert env_parts("vsgym/PinholeServo-v0", horizon=100)[1].horizon == 100
    assert env_parts(TRACK_ENV_ID, horizon=100)[1].horizon == 100


def test_sensor_config_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="exposure"):
        SensorConfig(exposure=-0.01)
    with pytest.raises(TypeError, match="max_subframes"):
        SensorConfig(exposure=0.01, max_subframes=2.5)
    with pytest.raises(ValueError, match="feature_source must be one of"):
        SensorConfig(features="sift")
    with pytest.raises(ValueError, match="initial_focal"):
        SensorConfig(zoom=True, initial_focal=10.0).camera()


# --- moving target -------------------------------------------------------------------------
def test_moving_target_is_smooth_bounded_seeded_and_moves_the_body():
    env = gym.make(TRACK_ENV_ID, **FAST)
    u = env.unwrapped
    task = u.task
    traces = []
    for _ in range(2):
        env.reset(seed=5)
        offsets = [np.zeros(3)]
        for _ in range(150):
            *_, info = env.step(np.zeros(6, dtype=np.float32))
            offsets.append(info["target_offset_m"])
        traces.append(np.array(offsets))
    np.testing.assert_array_equal(traces[0], traces[1])  # same seed, same trajectory
    dt = u.robot.dt
    v = np.diff(traces[0], axis=0) / dt
    a = np.diff(v, axis=0) / dt
    assert np.linalg.norm(v, axis=1).max() <= task.speed * (1 + 1e-9)
    assert np.linalg.norm(a, axis=1).max() <= task.acceleration * (1 + 1e-6)
    assert np.linalg.norm(traces[0][-1]) > 0.01  # it did move
    u.camera_image()  # this env renders nothing else: its body follows for images
    pos, _ = p.getBasePositionAndOrientation(
        u.world.bodies["target"], physicsClientId=u.world.client_id
    )
    np.testing.assert_allclose(pos, u.T_wt[:3, 3], atol=1e-9)  # the body moved in PyBullet
    np.testing.assert_allclose(u.T_wc_goal[:3, 3] - task.T_wc_goal0[:3, 3], traces[0][-1])
    env.reset(seed=6)
    assert not np.any(u.task.offset)  # back at the start
    env.close()


def test_analytic_controller_tracks_the_moving_target():
    """IBVS (a proportional law) lags a target moving at v by about v / lambda."""
    gain = 2.0
    env = gym.make(TRACK_ENV_ID, **FAST)
    policy = AnalyticPolicy("points", gain=gain)
    speed = env.unwrapped.task.speed
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        policy.reset(env)
        errors = []
        for _ in range(300):
            obs, _, term, trunc, info = env.step(policy(obs))
            errors.append(info["pose_error_m"])
            if term or trunc:
                break
        assert term and not trunc and info["end_reason"] == "success", (seed, info["end_reason"])
        assert max(errors[60:]) < speed / gain + 0.002, (seed, max(errors[60:]))
    env.close()


# --- copies, pickles and dropped envs ----------------------------------------------------------
def _connected() -> int:
    return sum(p.isConnected(physicsClientId=i) for i in range(256))


def test_deepcopy_has_its_own_client():
    env = gym.make("vsgym/PinholeServo-v0", **FAST)
    env.reset(seed=0)
    twin = copy.deepcopy(env)
    u, t = env.unwrapped, twin.unwrapped
    assert t.world.client_id != u.world.client_id
    pose = u.robot.camera_pose()
    t.reset(seed=0)
    for _ in range(5):
        twin.step(np.full(6, 0.5, dtype=np.float32))
    np.testing.assert_array_equal(u.robot.camera_pose(), pose)  # the original did not move
    twin.close()
    env.step(np.zeros(6, dtype=np.float32))  # and still works
    env.close()


@pytest.mark.parametrize(
    "env_id", [RESIDUAL_ENV_ID, ZOOM_CONTROL_ID, ZOOM_TRACK_ID, "vsgym/ZoomServo-v0"]
)
def test_pickled_env_resets_like_the_original(env_id):
    kwargs = {"detection": "fast"} if env_id == ZOOM_CONTROL_ID else {}
    env = gym.make(env_id, **kwargs)
    again = pickle.loads(pickle.dumps(env))
    a, _ = env.reset(seed=3)
    b, _ = again.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    action = np.full(env.action_space.shape, 0.1, dtype=np.float32)
    np.testing.assert_array_equal(env.step(action)[0], again.step(action)[0])
    env.close()
    again.close()


def test_step_before_reset_is_refused():
    env = ServoEnv(control="kinematic")
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(6))
    env.close()


def test_dropped_envs_release_their_clients():
    gc.collect()
    before = _connected()
    for k in range(100):
        env = ServoEnv(control="kinematic") if k % 2 else gym.make("vsgym/ZoomServo-v0")
        assert _connected() <= before + 2
        del env
    gc.collect()
    assert _connected() == before


# --- options, noise, policies ----------------------------------------------------------------
@pytest.mark.parametrize("env_id", [SERVO_ENV_IDS[0], RESIDUAL_ENV_ID, ZOOM_CONTROL_ID])
def test_reset_options_are_checked(env_id):
    env = gym.make(env_id)
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options="notadict")
    with pytest.raises(ValueError, match="unknown reset option 'erors'"):
        env.reset(seed=0, options={"erors": {"focal": 0.1}})
    env.reset(seed=0, options={"errors": {"focal": 0.2}})
    u = env.unwrapped
    assert u.nominal_model.camera.f == pytest.approx(1.2 * u.camera0.f)
    env.close()


def test_pixel_noise_applies_to_detected_features():
    uv = {}
    for noise in (0.0, 2.0):
        env = gym.make("vsgym/PinholeServo-v0", feature_source="detected", pixel_noise=noise)
        _, info = env.reset(seed=4)
        uv[noise] = info["uv"]
        env.close()
    diff = uv[2.0] - uv[0.0]
    assert 0.5 < diff.std() < 4.0


def test_analytic_policy_refuses_a_non_finite_twist(monkeypatch):
    env = gym.make("vsgym/PinholeServo-v0", **FAST)
    obs, _ = env.reset(seed=0)
    policy = AnalyticPolicy("points")
    with pytest.raises(ValueError, match="reset"):
        policy(obs)
    policy.reset(env)
    monkeypatch.setattr(policy, "twist", lambda uv: np.full(6, np.nan))
    with pytest.raises(ValueError, match="non-finite twist"):
        policy(obs)
    env.close()


@pytest.mark.parametrize("obs_mode", ["image", "dict"])
def test_resize_image_gives_the_smaller_image(obs_mode):
    env = ResizeImage(gym.make("vsgym/PinholeServo-v0", obs_mode=obs_mode, **FAST), (32, 24))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    image = obs["image"] if obs_mode == "dict" else obs
    full = env.unwrapped.camera_image()
    assert image.shape == (24, 32, 3) and full.shape == (128, 128, 3)
    # a box filter keeps the mean colour
    np.testing.assert_allclose(image.reshape(-1, 3).mean(0), full.reshape(-1, 3).mean(0), atol=2)
    env.close()
    with pytest.raises(TypeError, match="image observation"):
        ResizeImage(gym.make("vsgym/PinholeServo-v0"))
    with pytest.raises(ValueError, match="two positive integers"):
        ResizeImage(gym.make("vsgym/PinholeServo-v0", obs_mode="image"), (0, 5))


def test_obs_image_size_is_the_rendered_image_resized():
    env = gym.make("vsgym/PinholeServo-v0", obs_mode="image", obs_image_size=(84, 84), **FAST)
    wrapped = ResizeImage(gym.make("vsgym/PinholeServo-v0", obs_mode="image", **FAST), (84, 84))
    obs, _ = env.reset(seed=3)
    ref, _ = wrapped.reset(seed=3)
    assert obs.shape == (84, 84, 3) and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, ref)
    action = np.full(6, 0.3)
    obs, *_ = env.step(action)
    ref, *_ = wrapped.step(action)
    np.testing.assert_array_equal(obs, ref)
    env.close()
    wrapped.close()
    with pytest.raises(ValueError, match="needs obs_mode"):
        gym.make("vsgym/PinholeServo-v0", obs_image_size=(84, 84))
    with pytest.raises(ValueError, match="must be > 0"):
        gym.make("vsgym/PinholeServo-v0", obs_mode="image", obs_image_size=(0, 84))


def test_the_pixel_id_passes_both_env_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from vsgym.envs import PIXEL_ENV_ID

    env = gym.make(PIXEL_ENV_ID)
    assert env.observation_space.shape == (84, 84, 3)
    assert env.unwrapped.task.difficulty == 0.5
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
