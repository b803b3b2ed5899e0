"""The batched feature servo envs: equal to the single-env dynamics, to the PyBullet env,
auto-reset, seeding, the single-env view, bad input, the SB3 adapter."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from scipy.spatial.transform import Rotation

import vsgym.envs  # noqa: F401  (registers the ids)
from vsgym.envs.batched import CONTROL_DT, BatchedServoEnv, FreeServoEnv
from vsgym.envs.layout import scaled_pixels, servo_layout
from vsgym.envs.servo_env import ServoEnv, env_parts
from vsgym.envs.task import feature_error
from vsgym.geometry import integrate_twist, invert, pose_error, transform_points

BATCHED_IDS = ("vsgym/PinholeServo-v0", "vsgym/ZoomServo-v0", "vsgym/FisheyeServo-v0")
ALL_BATCHED_IDS = BATCHED_IDS + ("vsgym/PinholeServoHard-v0",)
MAX_TWIST = np.array([0.1] * 3 + [0.5] * 3)  # ServoEnv's defaults


def make_vec(env_id, n, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


# --- a per-env reference, from the single-env functions (not the batched kernels) ----------
class _Sensor:
    """What ``ServoTask.sample_start`` reads of a sensor."""

    def __init__(self, camera, task):
        self.camera, self.task = camera, task

    def points_in_world(self):
        return transform_points(self.task.T_wt0, self.task.target.points)

    def points_in_camera(self, T):
        return transform_points(invert(T) @ self.task.T_wt0, self.task.target.points)


class _ReachEverything:
    """An arm whose inverse kinematics reaches every pose exactly."""

    def inverse_kinematics(self, T, q0=None):
        return T, 0.0


class Reference:
    """One sub-env stepped alone: ``ServoTask``, the camera models, ``feature_error``,
    ``scaled_pixels``, ``servo_layout``, ``integrate_twist`` and the reward's spec."""

    def __init__(self, env_id, seed, horizon=300, **kwargs):
        _, self.task = env_parts(env_id, **kwargs)
        self.sensor = _Sensor(env_parts(env_id, **kwargs)[0].camera(), self.task)
        self.cam0 = self.sensor.camera
        self.rng = np.random.default_rng(seed)  # what gymnasium's np_random(seed) gives
        self.goal = self.task.goal_pose()
        self.uv_star = self.cam0.project(self.sensor.points_in_camera(self.goal))[0]
        self.layout = servo_layout(self.task.n_points)
        self.horizon = horizon

    def reset(self):
        self.sensor.camera = self.cam0  # the lens back at the start focal, as ServoEnv.reset
        self.task.draw_model(self.rng, self.cam0, self.uv_star, MAX_TWIST, CONTROL_DT)
        self.T = self.task.sample_start(self.rng, self.sensor, _ReachEverything(), None)
        self.steps = 0
        obs, uv, _, e = self._measure()
        self.e = e
        return obs, uv

    def _measure(self):
        cam = self.sensor.camera
        uv, valid = cam.project(self.sensor.points_in_camera(self.T))
        visible = valid & cam.in_image(uv)
        focal = 0.0
        if cam.zoom is not None:
            focal = (cam.f - cam.zoom.f_min) / (cam.zoom.f_max - cam.zoom.f_min) * 2 - 1
        n = self.task.n_points
        obs = self.layout.pack(
            uv=scaled_pixels(uv, visible, cam.width, cam.height),
            uv_star=scaled_pixels(self.uv_star, np.ones(n, bool), cam.width, cam.height),
            visible=visible.astype(float),
            focal=focal,
        )
        # with zoom, the error at the reference focal (a zoom cannot fake an approach)
        return obs, uv, visible, feature_error(uv, visible, self.uv_star, cam, self.cam0.f)

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=float), -1, 1)
        self.T = integrate_twist(self.T, a[:6] * MAX_TWIST, CONTROL_DT)
        cam = self.sensor.camera
        if cam.zoom is not None:
            self.sensor.camera = cam.zoomed(a[6] * cam.zoom.max_rate, CONTROL_DT)
        self.steps += 1
        obs, uv, visible, e = self._measure()
        t_err, r_err = pose_error(self.T, self.goal)
        success = t_err < self.task.success_translation and r_err < self.task.success_rotation
        lost = not visible.all()
        # the reward's spec: potential -3 log(e + 1e-3), time, success, failure costs
        reward = 3 * (np.log(self.e + 1e-3) - np.log(e + 1e-3)) - 0.01
        most_progress = 3 * (np.log(2 + 1e-3) - np.log(1e-3))  # e from 2 to 0
        if success:  # the contract: above any episode's progress, by 10
            reward += 10 + most_progress
        elif lost:
            reward -= self.task.failure_penalty + most_progress + 0.01 * (self.horizon - self.steps)
        self.e = e
        terminated = success or lost
        truncated = not terminated and self.steps >= self.horizon
        return obs, uv, reward, terminated, truncated


def towards_goal(T, goal, max_twist=MAX_TWIST, gain=3.0):
    """A unit twist that brings cameras at T (k, 4, 4) to the goal (camera frame)."""
    D = invert(T) @ goal
    twist = gain * np.concatenate([D[:, :3, 3], Rotation.from_matrix(D[:, :3, :3]).as_rotvec()], 1)
    return np.clip(twist / max_twist, -1, 1)


def mixed_actions(env, rng):
    """Sub-env 0 servos to the goal, 1 turns away (loses the target), the rest dither."""
    n, dim = env.num_envs, env.single_action_space.shape[0]
    a = rng.uniform(-0.02, 0.02, (n, dim))
    a[0, :6] = towards_goal(env.camera_poses[:1], env.goal)[0]
    a[1] = rng.uniform(-1, 1, dim)
    a[1, [0, 4]] = 1.0
    return a


# --- dynamics -----------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ALL_BATCHED_IDS)
def test_sub_envs_equal_the_single_env_reference_step_for_step(env_id):
    n, seed, horizon = 4, 11, 60
    env = make_vec(env_id, n, horizon=horizon, autoreset_mode="SameStep")
    refs = [Reference(env_id, seed + i, horizon=horizon) for i in range(n)]
    obs, info = env.reset(seed=seed)
    for i, ref in enumerate(refs):
        ref_obs, ref_uv = ref.reset()
        np.testing.assert_allclose(info["uv"][i], ref_uv, rtol=0, atol=1e-9)
        np.testing.assert_allclose(obs[i], ref_obs, rtol=0, atol=1e-6)
    rng = np.random.default_rng(0)
    ends = {"success": 0, "lost_features": 0, "truncated": 0}
    for _ in range(150):
        a = mixed_actions(env, rng)
        obs, reward, terminated, truncated, info = env.step(a)
        for i, ref in enumerate(refs):
            ref_obs, ref_uv, ref_reward, ref_term, ref_trunc = ref.step(a[i])
            assert (terminated[i], truncated[i]) == (ref_term, ref_trunc)
            assert reward[i] == pytest.approx(ref_reward, abs=1e-9)
            last_obs = info["final_obs"][i] if ref_term or ref_trunc else obs[i]
            np.testing.assert_allclose(last_obs, ref_obs, rtol=0, atol=1e-6)
            if ref_term or ref_trunc:
                final = info["final_info"]
                np.testing.assert_allclose(final["uv"][i], ref_uv, rtol=0, atol=1e-9)
                reason = final["end_reason"][i] if ref_term else "truncated"
                ends[reason] += 1
                ref_obs, ref_uv = ref.reset()
                np.testing.assert_allclose(obs[i], ref_obs, rtol=0, atol=1e-6)
            np.testing.assert_allclose(info["uv"][i], ref_uv, rtol=0, atol=1e-9)
            np.testing.assert_allclose(env.camera_poses[i], ref.T, rtol=0, atol=1e-9)
    assert all(ends.values()), ends  # every kind of episode end was compared


@pytest.mark.parametrize("env_id", BATCHED_IDS)
def test_matches_the_pybullet_env_with_kinematic_control(env_id):
    """Same seed, same start; each step moves the arm's camera by the exact motion of the
    twist up to the arm's joint integration and damped inverse (~1e-4 per step)."""
    env = make_vec(env_id, 1)
    pb = ServoEnv(control="kinematic", **gym.spec(env_id).kwargs)
    try:
        obs, info = env.reset(seed=5)
        pb_obs, pb_info = pb.reset(seed=5)
        np.testing.assert_allclose(env.camera_poses[0], pb.camera_pose, atol=1e-6)
        np.testing.assert_allclose(obs[0], pb_obs, atol=1e-5)
        rng = np.random.default_rng(1)
        compared = 0
        for _ in range(25):
            compared += 1
            a = rng.uniform(-0.05, 0.05, env.action_space.shape)
            a[0, :6] += 0.5 * towards_goal(pb.camera_pose[None], pb.T_wc_goal)[0]
            a[0, 6:] = -0.3  # zoom out, the target stays in view (and the focal changes)
            exact = integrate_twist(pb.camera_pose, np.clip(a[0, :6], -1, 1) * MAX_TWIST, 1 / 30)
            obs, reward, terminated, _, info = env.step(a)
            pb_obs, pb_reward, pb_terminated, _, pb_info = pb.step(a[0])
            np.testing.assert_allclose(pb.camera_pose, exact, atol=2e-4)  # one step
            np.testing.assert_allclose(env.camera_poses[0], pb.camera_pose, atol=2e-3)
            np.testing.assert_allclose(obs[0], pb_obs, atol=5e-3)
            assert reward[0] == pytest.approx(pb_reward, abs=0.02)  # 10 x feature errors
            terms, pb_terms = info["reward_terms"], pb_info["reward_terms"]
            mine = {k: v[0] for k, v in terms.items() if not k.startswith("_")}
            assert mine == pytest.approx(pb_terms, abs=0.02)
            assert env.focal[0] == pytest.approx(pb_info["focal"])
            assert terminated[0] == pb_terminated
            if terminated[0]:
                break
        assert compared > 10
    finally:
        pb.close()


def test_starts_match_the_pybullet_env_with_calibration_errors_and_after_resets():
    kwargs = {"focal_error": 0.2, "depth_error": 0.1, "difficulty": 1.5}
    env = make_vec("vsgym/FisheyeServo-v0", 1, **kwargs)
    pb = ServoEnv(control="kinematic", camera="fisheye", **kwargs)
    try:
        env.reset(seed=21)
        pb.reset(seed=21)
        for _ in range(3):  # the next episodes of the same streams
            np.testing.assert_allclose(env.camera_poses[0], pb.camera_pose, atol=1e-6)
            env.reset_subenvs(np.ones(1, dtype=bool))
            pb.reset()
    finally:
        pb.close()


def test_spaces_and_layout_are_the_pybullet_envs():
    for env_id in ALL_BATCHED_IDS:
        env = make_vec(env_id, 3)
        assert isinstance(env, BatchedServoEnv)
        single = gym.make(env_id, control="kinematic")
        assert env.single_action_space == single.action_space
        assert env.single_observation_space == single.observation_space
        assert env.action_space.shape == (3,) + single.action_space.shape
        assert env.layout == single.unwrapped.layout
        assert CONTROL_DT == single.unwrapped.robot.dt
        single.close()
    with pytest.raises(gym.error.Error):  # the moving target has no batched version
        make_vec("vsgym/PinholeTrackServo-v0", 2)
    assert isinstance(gym.make_vec("vsgym/PinholeServo-v0", 2), BatchedServoEnv)  # default
    sync = gym.make_vec("vsgym/PinholeServo-v0", 2, vectorization_mode="sync", control="kinematic")
    assert isinstance(sync, gym.vector.SyncVectorEnv)  # PyBullet sub-envs on request
    sync.close()


def test_info_holds_the_reward_terms_and_end_reasons():
    env = make_vec("vsgym/PinholeServo-v0", 3)
    env.reset(seed=0)
    a = np.zeros((3, 6))
    a[1] = [1, 0, 0, 0, 1, 0]  # off the image quickly
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(a)
        if terminated[1]:
            break
    assert terminated[1] and info["end_reason"][1] == "lost_features"
    total = sum(info["reward_terms"][k] for k in ("progress", "time", "success", "failure"))
    np.testing.assert_allclose(reward, total)
    assert info["reward_terms"]["failure"][1] < -30 and info["_reward_terms"].all()
    assert not info["is_success"].any() and info["_is_success"].all()
    assert env.observation_space.contains(obs)


# --- auto-reset and seeding ---------------------------------------------------------------
def _run_until_end(env, sub=1):
    a = np.zeros(env.action_space.shape)
    a[sub] = [1, 0, 0, 0, 1, 0] + [0] * (a.shape[1] - 6)
    for _ in range(100):
        out = env.step(a)
        if out[2][sub]:
            return out
    raise AssertionError("the sub-env did not end")


def test_next_step_autoreset_starts_the_next_episode_after_the_end():
    env = make_vec("vsgym/PinholeServo-v0", 3)
    ref = make_vec("vsgym/PinholeServo-v0", 3, autoreset_mode="SameStep")
    env.reset(seed=4)
    ref.reset(seed=4)
    *_, info = _run_until_end(env)
    ref_obs, *_ = _run_until_end(ref)
    obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert reward[1] == 0 and not terminated[1] and not truncated[1]
    np.testing.assert_array_equal(obs[1], ref_obs[1])  # the same new episode
    assert env.steps[1] == 0 and env.steps[0] > 1
    assert not info["_reward_terms"][1] and info["_feature_error"].all()


def test_same_step_autoreset_reports_the_final_observation():
    env = make_vec("vsgym/FisheyeServo-v0", 3, autoreset_mode=AutoresetMode.SAME_STEP)
    env.reset(seed=2)
    obs, reward, terminated, truncated, info = _run_until_end(env)
    assert info["_final_obs"].tolist() == [False, True, False]
    assert info["final_obs"][1].shape == obs[1].shape
    assert not np.array_equal(info["final_obs"][1], obs[1])
    assert info["final_info"]["end_reason"][1] == "lost_features"
    assert env.steps[1] == 0 and info["visible_count"][1] == env.n_points


def test_disabled_autoreset_needs_a_masked_reset():
    env = make_vec("vsgym/PinholeServo-v0", 3, autoreset_mode="Disabled")
    env.reset(seed=2)
    _run_until_end(env)
    with pytest.raises(ValueError, match="reset_mask"):
        env.step(np.zeros(env.action_space.shape))
    before = env.camera_poses
    obs, info = env.reset(options={"reset_mask": np.array([False, True, False])})
    assert info["_feature_error"].tolist() == [False, True, False]
    np.testing.assert_array_equal(env.camera_poses[[0, 2]], before[[0, 2]])
    env.step(np.zeros(env.action_space.shape))


def test_seeding_per_sub_env():
    env = make_vec("vsgym/ZoomServo-v0", 4)
    obs, _ = env.reset(seed=7)
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs, again)
    assert len({o.tobytes() for o in obs}) == 4  # four different starts
    one = make_vec("vsgym/ZoomServo-v0", 1)
    for i in range(4):
        np.testing.assert_array_equal(one.reset(seed=7 + i)[0][0], obs[i])
    mixed, _ = env.reset(seed=[9, None, 7 + 2, None])
    np.testing.assert_array_equal(mixed[2], obs[2])
    np.testing.assert_array_equal(mixed[0], one.reset(seed=9)[0][0])
    nxt, _ = env.reset()  # no seed: every stream goes on, to new episodes
    assert not np.array_equal(nxt[2], obs[2])


def test_fast_start_draws_have_the_same_distribution_and_streams_of_their_own():
    exact = make_vec("vsgym/PinholeServo-v0", 1000)
    fast = make_vec("vsgym/PinholeServo-v0", 1000, start_draws="fast")
    exact.reset(seed=0)
    fast.reset(seed=0)
    offsets = []
    for env in (exact, fast):
        D = invert(env.camera_poses) @ env.goal  # the goal in each start's camera frame
        assert env.reset()[1]["visible_count"].min() == env.n_points
        offsets.append(
            (
                D[:, :3, 3].std(axis=0),
                np.abs(Rotation.from_matrix(D[:, :3, :3]).as_rotvec()).max(axis=0),
            )
        )
    np.testing.assert_allclose(offsets[0][0], offsets[1][0], rtol=0.15)  # translation std
    np.testing.assert_allclose(offsets[0][1], offsets[1][1], rtol=0.15)  # rotation bounds
    assert not np.allclose(exact.camera_poses[:5], fast.camera_poses[:5])  # other draws
    one = make_vec("vsgym/PinholeServo-v0", 1, start_draws="fast")
    for i in (0, 7):  # a sub-env's episodes depend on its own seed only
        one.reset(seed=i)
        fast.reset(seed=0)
        for _ in range(3):
            np.testing.assert_array_equal(one.camera_poses[0], fast.camera_poses[i])
            one.reset()
            fast.reset()


def test_pixel_noise_is_seeded():
    env = make_vec("vsgym/PinholeServo-v0", 2, pixel_noise=0.5)
    quiet = make_vec("vsgym/PinholeServo-v0", 2)
    a, info_a = env.reset(seed=3)
    b, info_b = env.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    _, info_q = quiet.reset(seed=3)
    d = info_a["uv"] - info_q["uv"]
    assert 0.05 < np.std(d) < 2.0  # noise of the given std on the same starts


# --- the single-env view --------------------------------------------------------------------
@pytest.mark.parametrize("env_id", BATCHED_IDS)
def test_single_env_view_passes_check_env(env_id):
    env = FreeServoEnv(**gym.spec(env_id).kwargs)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    np.testing.assert_array_equal(obs, make_vec(env_id, 1).reset(seed=3)[0][0])
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and isinstance(info["is_success"], bool)
    assert set(info["reward_terms"]) == {"progress", "time", "success", "failure"}


# --- bad input ------------------------------------------------------------------------------
def test_bad_actions_and_arguments_raise():
    env = make_vec("vsgym/PinholeServo-v0", 2)
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros((2, 6)))
    env.reset(seed=0)
    nan = np.zeros((2, 6))
    nan[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"sub-envs \[1\].*NaN"):
        env.step(nan)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 7)))
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown reset option 'errors'"):
        env.reset(options={"errors": {}})
    with pytest.raises(ValueError, match="feature_source='true'.*vectorization_mode='sync'"):
        gym.make_vec("vsgym/PinholeServo-v0", 2, feature_source="detected")  # the default
    with pytest.raises(ValueError, match="obs_mode"):
        BatchedServoEnv(2, obs_mode="image")
    with pytest.raises(TypeError, match="colour"):
        BatchedServoEnv(2, colour="red")
    with pytest.raises(ValueError, match="num_envs"):
        BatchedServoEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        BatchedServoEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="horizon"):
        BatchedServoEnv(2, horizon=0)
    with pytest.raises(ValueError, match="control"):
        BatchedServoEnv(2, control="torque")
    single = FreeServoEnv()
    single.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        single.step(np.full(6, np.nan))


# --- stable-baselines3 ------------------------------------------------------------------------
def test_sb3_adapter_reports_ended_episodes():
    pytest.importorskip("stable_baselines3")
    from vsgym.envs.sb3_vec import make_batched_vec_env

    venv = make_batched_vec_env("vsgym/PinholeServo-v0", 3, seed=4, horizon=5)
    obs = venv.reset()
    same = make_vec("vsgym/PinholeServo-v0", 3).reset(seed=4)[0]
    np.testing.assert_array_equal(obs, same)
    a = np.zeros((3, 6), np.float32)
    a[1] = [1, 0, 0, 0, 1, 0]
    for _ in range(5):
        obs, reward, done, infos = venv.step(a)
        if done[1]:
            break
    assert done[1] and infos[1]["TimeLimit.truncated"] is False
    assert infos[1]["end_reason"] == "lost_features" and infos[1]["is_success"] is False
    assert infos[1]["terminal_observation"].shape == obs[1].shape
    assert reward.dtype == np.float32 and done.dtype == bool
    while not done[0]:
        obs, reward, done, infos = venv.step(a)
    assert infos[0]["TimeLimit.truncated"] is True  # the horizon
    assert venv.get_attr("horizon") == [5, 5, 5]
    venv.set_options({"errors": {"focal": 0.1}})
    with pytest.raises(ValueError, match="no reset options"):
        venv.reset()


def test_sb3_adapter_trains_a_tiny_ppo():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from vsgym.envs.sb3_vec import make_batched_vec_env

    venv = VecMonitor(make_batched_vec_env("vsgym/ZoomServo-v0", 16, seed=0))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(1024)
    assert model.num_timesteps == 1024
    assert len(model.ep_info_buffer) > 0  # episodes ended and were counted
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (16, 7)


def test_vsgym_train_vec_batched_trains_and_evaluates_on_pybullet(tmp_path, tiny_ppo):
    pytest.importorskip("stable_baselines3")
    import json

    from vsgym.cli import main

    logs = tmp_path / "logs"
    argv = ["train", "--env", "vsgym/PinholeServo-v0", "--algo", "ppo", "--vec", "batched",
            "--n-envs", "8", "--timesteps", "512", "--log-folder", str(logs), "--hyperparams",
            str(tiny_ppo), "--env-kwargs", "control=kinematic", "max_episode_steps=20",
            "--eval-freq", "256", "--eval-episodes", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    run_dir = logs / "ppo" / "vsgym-PinholeServo-v0_1"
    assert "--vec batched" in (run_dir / "command.txt").read_text()
    record = json.loads((run_dir / "evaluations.json").read_text())
    assert [e["timesteps"] for e in record["evaluations"]] == [256, 512]
    assert record["evaluations"][0]["episode_lengths"][0] <= 20  # on the PyBullet env
    assert (run_dir / "monitor" / "batched.monitor.csv").read_text().count("\n") > 2
    with pytest.raises(ValueError, match="vec"):
        from vsgym.training.train import train

        train("vsgym/PinholeServo-v0", "ppo", vec="gpu", log_folder=tmp_path)
