import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers import IBVS, InvariantFeatures, make_features
from vsgym.controllers.finite_difference import interaction_error, numerical_interaction
from vsgym.controllers.invariant import (
    invariant_interaction,
    invariant_points,
    invariant_transform,
    model_reference,
    moment_matrix,
    triangular_rate,
    upper_cholesky,
)
from vsgym.freecam import run_servo
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target, random_target

TARGET = get_target("malis7")


def random_K(rng):
    f = rng.uniform(200, 4000)
    K = np.array(
        [
            [f, rng.uniform(-0.2, 0.2) * f, rng.uniform(-500, 1500)],
            [0, rng.uniform(0.5, 2.0) * f, rng.uniform(-500, 1500)],
            [0, 0, 1],
        ]
    )
    return K


def camera_points(rng, target=TARGET):
    pose = target.desired_pose @ pose_from_rotvec(
        rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.1, 0.1, 3)
    )
    return transform_points(invert(pose), target.points)


def test_q_is_the_same_for_random_intrinsics():
    rng = np.random.default_rng(0)
    for _ in range(50):
        X = camera_points(rng)
        m = np.c_[X[:, :2] / X[:, 2:], np.ones(len(X))]
        q_m = invariant_points(m)  # eq. (9)
        K = random_K(rng)
        q_p = invariant_points(m @ K.T)  # eq. (8) from the pixels p = K m
        np.testing.assert_allclose(q_p, q_m, atol=1e-10, rtol=0)
        np.testing.assert_allclose(q_m[:, 2], 1.0, atol=1e-12)  # T_m[2, 2] = 1


def test_feature_value_does_not_depend_on_the_nominal_camera():
    rng = np.random.default_rng(1)
    X = camera_points(rng)
    uv, _ = PinholeCamera(1670, 384, 288, 768, 576).project(X)
    values = [
        InvariantFeatures(
            PinholeCamera(
                rng.uniform(300, 3000),
                rng.uniform(0, 700),
                rng.uniform(0, 500),
                768,
                576,
                skew=rng.uniform(-0.1, 0.1),
                aspect=rng.uniform(0.8, 1.2),
            )
        ).value(uv)
        for _ in range(10)
    ]
    for v in values[1:]:
        np.testing.assert_allclose(v, values[0], atol=1e-10, rtol=0)


def test_upper_factor_and_eq7():
    rng = np.random.default_rng(2)
    X = camera_points(rng)
    m = X[:, :2] / X[:, 2:]
    K = random_K(rng)
    p = m @ K[:2, :2].T + K[:2, 2]
    T_m, T_p = invariant_transform(m), invariant_transform(p)
    for T, pts in ((T_m, m), (T_p, p)):
        assert np.allclose(np.tril(T, -1), 0) and np.all(np.diag(T) > 0)
        np.testing.assert_allclose(T @ T.T, moment_matrix(pts), rtol=1e-12)
    np.testing.assert_allclose(T_p, K @ T_m, rtol=1e-10, atol=1e-9 * np.abs(T_p).max())
    with pytest.raises(ValueError, match="positive definite"):
        upper_cholesky(-np.eye(3))


def test_triangular_rate_solves_the_lyapunov_like_equation():
    rng = np.random.default_rng(3)
    m = camera_points(rng)[:, :2] / camera_points(rng)[:, 2:]
    S = moment_matrix(m)
    T = upper_cholesky(S)
    B = rng.normal(size=(3, 3))
    S_dot = B + B.T
    S_dot[2, 2] = 0.0  # normalized points: S[2, 2] = 1 is constant
    A = triangular_rate(T, S_dot)
    np.testing.assert_allclose(A @ S + S @ A.T, S_dot, atol=1e-12)
    assert np.allclose(np.tril(A, -1), 0) and np.allclose(A[2], 0)


def q_of_points(X):
    return invariant_points(X[:, :2] / X[:, 2:]).reshape(-1)


@pytest.mark.parametrize("seed", range(5))
def test_appendix_a_interaction_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    target = random_target(rng, 6, relief=0.1, half_width=0.3) if seed % 2 else TARGET
    X = camera_points(rng, target)
    L = invariant_interaction(X[:, :2] / X[:, 2:], X[:, 2]).reshape(-1, 6)
    assert interaction_error(L, numerical_interaction(q_of_points, X)) < 1e-5
    assert np.allclose(L[2::3], 0)  # q_z = 1 does not move


@pytest.mark.parametrize(
    "camera",
    [
        PinholeCamera(700, 300, 200, 800, 600, skew=0.05, aspect=1.1),
        UnifiedCamera(500, 300, 300, 600, 600, 1.2),
    ],
    ids=["pinhole", "unified"],
)
def test_feature_set_interaction_matches_finite_differences(camera):
    rng = np.random.default_rng(4)
    X = camera_points(rng)
    feats = make_features("invariant", camera)
    uv, _ = camera.project(X)
    L = feats.interaction(uv, camera.depth(X))
    assert L.shape == (2 * len(X), 6)
    L_num = numerical_interaction(lambda Y: feats.value(camera.project(Y)[0]), X)
    assert interaction_error(L, L_num) < 1e-5


def test_batched_interaction_equals_single():
    rng = np.random.default_rng(5)
    X = np.stack([camera_points(rng) for _ in range(3)])
    m, Z = X[..., :2] / X[..., 2:], X[..., 2]
    batch = invariant_interaction(m, Z)
    for b in range(3):
        np.testing.assert_allclose(batch[b], invariant_interaction(m[b], Z[b]), atol=1e-14)


def test_reference_from_model_equals_reference_from_any_image():
    rng = np.random.default_rng(6)
    goal = TARGET.desired_pose @ pose_from_rotvec([0.05, -0.1, 0.2], [0.02, 0.01, -0.1])
    q_model = model_reference(TARGET.points, goal)
    X = transform_points(invert(goal), TARGET.points)
    for _ in range(5):
        K = random_K(rng)
        p = (X / X[:, 2:]) @ K.T
        np.testing.assert_allclose(invariant_points(p), q_model, atol=1e-10)


@pytest.mark.parametrize(
    "points, message",
    [
        (np.c_[np.linspace(0, 1, 5), 2 * np.linspace(0, 1, 5) + 1], "collinear"),
        (np.ones((5, 2)), "collinear"),
        (np.random.default_rng(0).normal(size=(3, 2)), "at least 4 points, got 3"),
        (np.full((5, 2), np.nan), "NaN"),
        (np.zeros((5, 4)), r"shape \(\.\.\., n, 2\) or \(\.\.\., n, 3\)"),
        (np.c_[np.eye(4)[:, :2], np.full(4, 2.0)], "last coordinate of 1"),
    ],
)
def test_bad_points_raise(points, message):
    with pytest.raises(ValueError, match=message):
        invariant_points(points)


@pytest.mark.parametrize("n", range(4, 10))
def test_rank_of_the_interaction_matrix_is_min_6_2n_minus_5(n):
    """(1/n) sum q q^T = I takes 5 of the 2n coordinates: n >= 6 points for 6 DOF."""
    X = random_target(np.random.default_rng(n), n, relief=0.2, half_width=0.4).points
    L = invariant_interaction(X[:, :2] / X[:, 2:], X[:, 2])[:, :2].reshape(-1, 6)
    assert np.linalg.matrix_rank(L, tol=1e-9) == min(6, 2 * n - 5)


def test_feature_set_needs_six_points():
    cam = PinholeCamera(800, 400, 400, 800, 800)
    uv = np.array([[100, 100], [700, 120], [650, 700], [120, 650], [400, 380.0]])
    with pytest.raises(ValueError, match="need at least 6 points, got 5"):
        make_features("invariant", cam).value(uv)
    with pytest.raises(ValueError, match="need at least 6 points, got 5"):
        make_features("invariant", cam).interaction(uv, np.ones(5))


def test_collinear_image_raises_in_the_feature_set():
    cam = PinholeCamera(800, 400, 400, 800, 800)
    uv = np.c_[np.linspace(100, 700, 6), np.full(6, 300.0)]
    with pytest.raises(ValueError, match="collinear"):
        make_features("invariant", cam).value(uv)
    with pytest.raises(ValueError, match="depth estimates must be > 0"):
        make_features("invariant", cam).interaction(uv + np.eye(6, 2) * 50, -np.ones(6))


def servo_with_reference_camera(features, ref_cam, servo_cam, nominal):
    X = transform_points(invert(TARGET.desired_pose), TARGET.points)
    uv_star, _ = ref_cam.project(X)
    ctrl = IBVS(make_features(features, nominal), uv_star, X[:, 2], gain=0.2, depth="desired")
    start = TARGET.desired_pose @ pose_from_rotvec(np.deg2rad([3, -5, 10]), [0.05, 0.03, -0.1])
    return run_servo(ctrl, servo_cam, TARGET, start, max_iter=1500, record=False)


def test_reference_with_one_camera_servo_with_another():
    """Malis' promise: learn s* with K1, servo with K2, reach the same pose."""
    K1 = PinholeCamera(2500, 384, 288, 768, 576)
    K2 = PinholeCamera(1200, 350, 300, 768, 576, aspect=1.05)
    nominal = PinholeCamera(1000, 384, 288, 768, 576)
    res = servo_with_reference_camera("invariant", K1, K2, nominal)
    assert res.status[0] == "converged", res.status
    assert res.translation_error[0] < 1e-3 and res.rotation_error[0] < np.deg2rad(0.1)
    same = servo_with_reference_camera("invariant", K2, K2, nominal)
    assert same.status[0] == "converged"
    np.testing.assert_allclose(res.final_poses[0], same.final_poses[0], atol=2e-3)
    # point features on the same task do not reach the goal: the reference is K1's image
    points = servo_with_reference_camera("points", K1, K2, nominal)
    assert points.status[0] != "converged"
    assert points.translation_error[0] > 0.01


def test_zero_error_gives_zero_twist_and_ibvs_works_with_it():
    cam = PinholeCamera(800, 400, 400, 800, 800)
    X = transform_points(invert(TARGET.desired_pose), TARGET.points)
    uv, _ = cam.project(X)
    ctrl = IBVS(make_features("invariant", cam), uv, X[:, 2])
    v, e = ctrl.twist(uv, X[:, 2])
    assert e.shape == (14,)
    np.testing.assert_allclose(v, 0, atol=1e-13)
