"""The varying true system in the envs, the unbalanced depth draws and the larger boxes."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

from vsgym.envs import RESIDUAL_ENV_ID, TRUE_SYSTEM_ENV_IDS, TRUE_SYSTEM_RANGES
from vsgym.envs.residual_env import MIN_DEPTH_IMBALANCE, ResidualServoEnv, unbalanced_depth_errors
from vsgym.geometry import adjoint, invert, relative_pose_error, transform_points

TAHRI6, MALIS7 = TRUE_SYSTEM_ENV_IDS


def _rollout(env, seed, steps=15):
    obs, info = env.reset(seed=seed)
    out = [obs, env.unwrapped.uv_star.copy(), env.unwrapped.nominal_model.depth_star]
    for _ in range(steps):
        obs, reward, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        out += [obs, np.float64(reward)]
        if term or trunc:
            break
    return out, info["true_system"]


def test_same_seed_same_episode_different_seeds_different_plants():
    env = gym.make(TAHRI6)
    a, plant_a = _rollout(env, 11)
    b, plant_b = _rollout(env, 11)
    c, plant_c = _rollout(env, 12)
    env.close()
    assert plant_a == plant_b and plant_a != plant_c
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[1], c[1])  # another plant, another reference image
    assert np.abs(plant_a["point_offsets"]).max() <= TRUE_SYSTEM_RANGES["target_points"]


def test_the_controller_gets_the_nominal_model_the_camera_sees_the_true_one():
    env = gym.make(MALIS7)
    servo = env.unwrapped
    nominal_camera, nominal_target = servo.camera0, servo.target
    _, info = env.reset(seed=3, options={"errors": {"focal": 0.0, "pp": 0.0, "depth": 0.0}})
    plant = info["true_system"]
    model = servo.nominal_model
    # the documented nominal camera and target, whatever the plant
    assert (model.camera.f, model.camera.u0) == (nominal_camera.f, nominal_camera.u0)
    X_nom = transform_points(invert(nominal_target.desired_pose), nominal_target.points)
    np.testing.assert_allclose(model.depth_star, X_nom[:, 2])
    # the true camera, target and mount of this episode
    true = servo.camera0
    assert true.f == pytest.approx(nominal_camera.f * (1 + plant["focal"]))
    assert true.u0 == pytest.approx(nominal_camera.u0 + plant["pp"][0])
    assert servo.target is nominal_target  # the task keeps the nominal target
    X_true = servo.world.target.points
    assert np.abs(X_true - nominal_target.points).max() > 0
    # the reference image: the true camera's image of the true target at the goal
    T_ct = invert(servo.T_wc_goal) @ servo.T_wt
    np.testing.assert_allclose(servo.uv_star, true.project(transform_points(T_ct, X_true))[0])
    D = invert(servo.plant.mount) @ servo.robot.hand_eye  # nominal -> true camera
    np.testing.assert_allclose(
        relative_pose_error(D)[1], np.linalg.norm(np.deg2rad(plant["mount_rotation_deg"]))
    )
    env.close()


def test_a_mounting_offset_moves_the_nominal_frame_by_the_commanded_twist():
    """The arm maps twists through its nominal mount: the nominal camera frame follows
    the command, the true camera (D away on the link) moves by Ad(D^-1) of it."""
    env = gym.make(TAHRI6, true_system={"mount_translation": 0.01, "mount_rotation": 5.0})
    servo = env.unwrapped
    env.reset(seed=0)
    robot, mount = servo.robot, servo.plant.mount
    D = invert(mount) @ robot.hand_eye
    assert np.abs(D - np.eye(4)).max() > 1e-3
    twist = np.array([0.01, -0.01, 0.02, 0.05, -0.03, 0.04])
    T_link0, T_c0 = robot.link_pose(), robot.camera_pose()
    robot.apply_twist(twist, T_c0)
    T_link1, T_c1 = robot.link_pose(), robot.camera_pose()
    dt = robot.dt
    for T0, T1, expected in (
        (T_link0 @ mount, T_link1 @ mount, twist),
        (T_c0, T_c1, adjoint(invert(D)) @ twist),
    ):
        rel = invert(T0) @ T1
        moved = np.concatenate([rel[:3, 3], Rotation.from_matrix(rel[:3, :3]).as_rotvec()])
        np.testing.assert_allclose(moved / dt, expected, atol=2e-3 * np.abs(twist).max())
    env.close()


@pytest.mark.parametrize("env_id", TRUE_SYSTEM_ENV_IDS)
def test_new_ids_pass_the_env_checker_and_reach_the_goal_with_the_base(env_id):
    env = gym.make(env_id)
    check_env(env.env.env)  # the residual wrapper, under OrderEnforcing and the checker
    assert env.unwrapped.n_points in (6, 7)
    successes = 0
    for seed in range(3):
        env.reset(seed=seed, options={"errors": {"focal": 0.0, "depth": 0.0}})
        for _ in range(300):
            *_, term, trunc, info = env.step(np.zeros(6, np.float32))
            if term or trunc:
                break
        successes += info["is_success"]
    assert successes == 3  # the nominal model is right but for the plant's variation
    env.close()


def test_invariant_base_on_the_new_ids():
    env = gym.make(MALIS7, base="invariant")
    obs, info = env.reset(seed=1)
    assert np.isfinite(info["base_action"]).all() and np.abs(info["base_action"]).max() > 0
    env.close()


def test_unbalanced_depth_errors_do_not_sum_to_zero():
    rng = np.random.default_rng(0)
    w = np.ones(4)
    for _ in range(200):
        e = unbalanced_depth_errors(rng, 0.4, w)
        size = np.abs(e).max()
        assert np.allclose(np.abs(e), size) and size <= 0.4
        assert abs(w @ e) >= MIN_DEPTH_IMBALANCE * w.sum() * size - 1e-12
    # in the env: the draws a seed gives, weighted by the nominal goal depths
    env = gym.make(TAHRI6)
    servo = env.unwrapped
    for seed in range(5):
        env.reset(seed=seed)
        z_nom = servo.camera0.depth(
            transform_points(invert(servo.target.desired_pose), servo.target.points)
        )
        rel = servo.nominal_model.depth_star / z_nom - 1  # the drawn per-point errors
        assert abs(z_nom @ rel) >= MIN_DEPTH_IMBALANCE * z_nom.sum() * np.abs(rel).max() - 1e-9
    env.close()


def test_error_scale_enlarges_every_box_and_one_changes_nothing():
    kwargs = {"target": "tahri6", "true_system": TRUE_SYSTEM_RANGES, "pp_error": 2.0}
    ranges, plant = ResidualServoEnv.error_box(**kwargs, error_scale=1.5)
    assert (ranges.focal, ranges.depth, ranges.pp) == pytest.approx((0.9, 0.6, 3.0))
    assert plant.mount_rotation == pytest.approx(3.0)
    with pytest.raises(ValueError, match="focal_error must be < 1"):
        ResidualServoEnv.error_box(error_scale=2.0)
    with pytest.raises(ValueError, match="error_scale must be > 0"):
        gym.make(RESIDUAL_ENV_ID, error_scale=-1.0)
    sensor, task = ResidualServoEnv.parts(**kwargs, error_scale=1.5)
    assert task.errors.ranges.focal == pytest.approx(0.9)
    assert task.errors.true_system.pp == pytest.approx(6.0)
    one, plain = gym.make(TAHRI6, error_scale=1.0), gym.make(TAHRI6)
    a, b = _rollout(one, 4, steps=5), _rollout(plain, 4, steps=5)
    assert a[1] == b[1] and all(np.array_equal(x, y) for x, y in zip(a[0], b[0]))
    wide = gym.make(TAHRI6, error_scale=1.5)
    drawn = [abs(_rollout(wide, s, steps=0)[1]["focal"]) for s in range(8)]
    assert max(drawn) > 0.1 and max(drawn) <= 0.15
    for env in (one, plain, wide):
        env.close()


def test_bad_true_system_arguments_raise():
    with pytest.raises(ValueError, match="true_system name must be one of"):
        gym.make("vsgym/PinholeServo-v0", true_system={"focus": 0.1})
    with pytest.raises(ValueError, match=r"true_system focal must be in \[0, 1\)"):
        gym.make("vsgym/PinholeServo-v0", true_system={"focal": 2.0})
    with pytest.raises(ValueError, match="fisheye env that renders nothing"):
        gym.make("vsgym/FisheyeServo-v0", feature_source="detected", true_system={"pp": 2.0})
    with pytest.raises(ValueError, match="the batched env has one true system"):
        gym.make_vec("vsgym/PinholeServo-v0", 2, vectorization_mode="vector_entry_point",
                     true_system={"focal": 0.1})  # fmt: skip
    with pytest.raises(RuntimeError, match="too wide for this camera and target"):
        env = gym.make("vsgym/PinholeServo-v0", true_system={"pp": 1000.0})
        try:
            for seed in range(3):
                env.reset(seed=seed)
        finally:
            env.close()


def test_rendered_targets_move_with_the_plant_and_feature_only_envs_keep_their_bodies():
    ranges = {"target_points": 0.2, "target_scale": 0.1}
    fast = gym.make("vsgym/PinholeServo-v0", feature_source="raster", true_system=ranges)
    world = fast.unwrapped.world
    fast.reset(seed=0)
    assert "target" not in world.bodies  # built for the first image only
    fast.unwrapped.camera_image()
    body = world.bodies["target"]
    first = world.target.points.copy()
    fast.reset(seed=1)
    assert world.bodies["target"] == body  # no rebuild (PyBullet leaks it)
    assert not np.array_equal(world.target.points, first)
    fast.close()
    # a detecting env rebuilds its discs: the detected reference is the true projection
    seen = gym.make("vsgym/PinholeServo-v0", feature_source="detected", true_system=ranges)
    servo = seen.unwrapped
    for seed in (0, 1):
        seen.reset(seed=seed)
        T_ct = invert(servo.T_wc_goal) @ servo.T_wt
        exact = servo.camera0.project(transform_points(T_ct, servo.world.target.points))[0]
        assert np.abs(servo.uv_star - exact).max() < 0.5  # px, the detector's own bias
    seen.close()


def test_a_degenerate_base_holds_still_instead_of_stopping_the_run():
    """sdelta on malis7, seed 10039: at step 280 two points lie nearly on one ray and the
    base twist is NaN; the residual env's base action is then zero, the episode ends."""
    env = gym.make(MALIS7, base="sdelta")
    env.reset(seed=10039)
    for _ in range(300):
        *_, term, trunc, info = env.step(np.zeros(6, np.float32))
        assert np.isfinite(info["base_action"]).all()
        if term or trunc:
            break
    assert env.unwrapped.steps == 300 and not info["is_success"]
    env.close()


def test_an_image_of_a_feature_only_env_shows_the_true_target():
    from vsgym.envs.detect import detect_blobs

    env = gym.make("vsgym/PinholeServo-v0", true_system={"target_points": 0.2})
    servo = env.unwrapped
    env.reset(seed=2)
    # at the goal every disc is well inside the true image (its reference is)
    image = servo.view(servo.camera0, servo.T_wc_goal)  # the bodies rebuilt for it
    found = detect_blobs(image, servo.sensor.palette)
    assert found.found.all() and np.abs(found.uv - servo.uv_star).max() < 0.5
    env.close()


def test_a_zoom_env_keeps_the_nominal_camera_and_the_true_start_focal():
    env = gym.make("vsgym/ZoomServo-v0", control="kinematic", true_system={"focal": 0.1})
    servo = env.unwrapped
    nominal_f = servo.camera0.f
    _, info = env.reset(seed=5, options={"errors": {"focal": 0.0}})
    model = servo.nominal_model
    assert model.camera.f == nominal_f and model.camera.zoom is None
    assert (
        model.focal0
        == servo.camera0.f
        == pytest.approx(nominal_f * (1 + info["true_system"]["focal"]))
    )
    assert servo.camera0.zoom is not None  # the true camera keeps its lens
    obs, *_ = env.step(np.zeros(7, np.float32))
    assert np.isfinite(obs).all()
    env.close()
