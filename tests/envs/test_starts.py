"""The start draw of the servo envs: its cheap view test and the arm's two IK solvers."""

import gymnasium as gym
import numpy as np
import pytest

import vsgym.envs  # noqa: F401
from vsgym.cameras import BrownConradyCamera, PinholeCamera, UnifiedCamera
from vsgym.envs import task as task_module
from vsgym.geometry import pose_from_rotvec

FAST = {"control": "kinematic"}


def starts(env, seeds):
    """Joint angles and camera pose of each seed's reset."""
    out = []
    for s in seeds:
        env.reset(seed=s)
        u = env.unwrapped
        out.append((u.robot.q.copy(), u.robot.camera_pose()))
    return out


@pytest.mark.parametrize(
    "camera",
    [
        PinholeCamera(600.0, 320.0, 240.0, 640, 480),
        UnifiedCamera(400.0, 320.0, 240.0, 640, 480, xi=1.71),
        BrownConradyCamera(600.0, 320.0, 240.0, 640, 480, k1=-0.3, k2=0.1),
    ],
    ids=["pinhole", "unified", "brown-conrady"],
)
def test_the_cheap_view_test_never_rejects_points_in_view(camera):
    rng = np.random.default_rng(0)
    rejected = 0
    for _ in range(3000):
        X = rng.normal([0.0, 0.0, 0.4], [0.3, 0.3, 0.4], (4, 3))
        if task_module._out_of_view(camera, X):
            rejected += 1
            assert not camera.visible(X).all()
    if not isinstance(camera, UnifiedCamera):  # a fisheye sees most of what is in front
        assert rejected > 1000  # it does the work: most of these draws are out of view


@pytest.mark.parametrize("env_id", ["vsgym/PinholeServo-v0", "vsgym/FisheyeServo-v0"])
def test_the_cheap_view_test_changes_no_start(env_id, monkeypatch):
    env = gym.make(env_id, **FAST)
    calls = []
    cheap = task_module._out_of_view

    def counted(camera, X):
        out = cheap(camera, X)
        calls.extend(out)
        return out

    monkeypatch.setattr(task_module, "_out_of_view", counted)
    with_it = starts(env, range(15))
    monkeypatch.setattr(
        task_module, "_out_of_view", lambda camera, X: np.zeros(X.shape[:-2], dtype=bool)
    )
    without = starts(env, range(15))
    for (q1, T1), (q2, T2) in zip(with_it, without, strict=True):
        assert np.array_equal(q1, q2) and np.array_equal(T1, T2)  # bit for bit
    if env_id == "vsgym/PinholeServo-v0":
        assert sum(calls) > len(calls) / 2  # most pinhole draws end at the cheap test


def one_draw_at_a_time(task, rng, sensor, robot, q_goal):
    """``ServoTask.sample_start`` as it was before its chunks: one candidate per loop."""
    goal = task.goal_pose()
    for _ in range(task_module.START_TRIES):
        rv = rng.uniform(-1, 1, 3) * task.start_rotation * task.difficulty
        t = rng.normal(0.0, 0.05 * task.difficulty, 3)
        T = goal @ pose_from_rotvec(rv, t)
        if sensor.camera.visible(sensor.points_in_camera(T)).all():
            q, err = robot.inverse_kinematics(T, q_goal)
            if err < 1e-5:
                return q
    raise AssertionError("no start")


@pytest.mark.parametrize("env_id", ["vsgym/PinholeServo-v0", "vsgym/PinholeServoHard-v0"])
def test_the_chunked_start_draw_is_the_one_at_a_time_draw_and_stream(env_id):
    u = gym.make(env_id, **FAST).unwrapped
    u.reset(seed=0)
    for seed in range(12):
        chunked, single = np.random.default_rng(seed), np.random.default_rng(seed)
        q = u.task.sample_start(chunked, u.sensor, u.robot, u.q_goal)
        q_ref = one_draw_at_a_time(u.task, single, u.sensor, u.robot, u.q_goal)
        assert np.array_equal(q, q_ref)  # bit for bit
        assert chunked.bit_generator.state == single.bit_generator.state  # left at the same draw


def test_newton_ik_draws_the_same_starts_to_5e7():
    exact = starts(gym.make("vsgym/PinholeServo-v0", **FAST), range(30))
    newton = starts(gym.make("vsgym/PinholeServo-v0", ik="newton", **FAST), range(30))
    for (_, T1), (_, T2) in zip(exact, newton, strict=True):
        np.testing.assert_allclose(T2, T1, rtol=0, atol=5e-7)


def test_newton_ik_falls_back_to_pybullet_far_from_q0():
    env = gym.make("vsgym/PinholeServo-v0", ik="newton", **FAST).unwrapped
    robot = env.robot
    q, err = robot.inverse_kinematics(env.T_wc_goal, np.zeros(robot.n))  # far: the home pose
    assert err < 1e-6
    robot.reset_joints(q)
    np.testing.assert_allclose(robot.camera_pose(), env.T_wc_goal, atol=1e-6)


def test_an_unknown_ik_solver_raises():
    with pytest.raises(ValueError, match="ik"):
        gym.make("vsgym/PinholeServo-v0", ik="fast")


def test_the_arms_solver_is_numpys_solve_bit_for_bit():
    from vsgym.envs.robot import _solve

    rng = np.random.default_rng(0)
    for _ in range(200):
        J = rng.normal(size=(6, 6))
        A, b = J @ J.T + 1e-4 * np.eye(6), rng.normal(size=6)
        assert np.array_equal(_solve(A, b), np.linalg.solve(A, b))


def test_the_default_ik_gives_the_starts_of_scipys_rotations_bit_for_bit(monkeypatch):
    """The refinement's rotation vectors and the IK target's quaternion on Python floats
    (``vsgym.geometry``) leave the seeded starts as scipy's Rotation gave them."""
    from scipy.spatial.transform import Rotation

    from vsgym.envs import robot as robot_module

    env = gym.make("vsgym/PinholeServo-v0", **FAST)
    ours = starts(env, range(20))
    monkeypatch.setattr(
        robot_module, "_scipy_rotation_vector", lambda R: Rotation.from_matrix(R).as_rotvec()
    )
    monkeypatch.setattr(
        robot_module, "quaternion_from_matrix", lambda R: Rotation.from_matrix(R).as_quat()
    )
    for (q1, _), (q2, _) in zip(ours, starts(env, range(20)), strict=True):
        assert np.array_equal(q1, q2)


def test_the_zoom_control_ids_take_the_ik_solver():
    exact = gym.make("vsgym/ZoomControlFast-v0")
    newton = gym.make("vsgym/ZoomControlFast-v0", ik="newton")
    for (_, T1), (_, T2) in zip(starts(exact, range(3)), starts(newton, range(3)), strict=True):
        np.testing.assert_allclose(T2, T1, rtol=0, atol=5e-7)
    with pytest.raises(ValueError, match="ik"):
        gym.make("vsgym/ZoomControlFast-v0", ik="fast")
