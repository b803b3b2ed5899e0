import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vsgym.geometry import (
    adjoint,
    integrate_twist,
    invert,
    make_pose,
    pose_error,
    pose_from_rotvec,
    quaternion_from_matrix,
    rotation_matrix,
    rotation_vector,
    rotation_vector_from_quaternion,
    se3_exp,
    skew,
    transform_points,
)


def twist_matrix(xi):
    M = np.zeros((4, 4))
    M[:3, :3] = skew(xi[3:])
    M[:3, 3] = xi[:3]
    return M


@pytest.mark.parametrize("scale", [1e-9, 1e-5, 1e-3, 0.1, 1.0, 3.0])
def test_se3_exp_matches_matrix_exponential(scale):
    rng = np.random.default_rng(0)
    xis = rng.normal(size=(20, 6)) * scale
    T = se3_exp(xis)
    for xi, Ti in zip(xis, T):
        np.testing.assert_allclose(Ti, expm(twist_matrix(xi)), atol=1e-13, rtol=1e-12)


def test_exponential_of_a_screw_composes():
    xi = np.array([0.1, -0.3, 0.2, 0.4, -0.2, 0.7])
    np.testing.assert_allclose(se3_exp(0.3 * xi) @ se3_exp(0.5 * xi), se3_exp(0.8 * xi), atol=1e-14)
    T0 = pose_from_rotvec([0.1, 0.2, 0.3], [1, 2, 3])
    np.testing.assert_allclose(integrate_twist(T0, xi, 0.8), T0 @ se3_exp(0.8 * xi), atol=1e-14)


def test_body_frame_twist_moves_along_the_camera_axes():
    # camera turned 90 deg about x: its z axis is the world's -y
    T = make_pose(Rotation.from_euler("x", 90, degrees=True).as_matrix(), [0, 0, 0])
    T1 = integrate_twist(T, np.array([0, 0, 0.5, 0, 0, 0]), 2.0)
    np.testing.assert_allclose(T1[:3, 3], [0, -1.0, 0], atol=1e-15)


def test_static_points_move_as_minus_v_minus_omega_cross_x():
    # the convention every interaction matrix relies on
    X = np.array([[0.3, -0.2, 1.4], [-0.5, 0.1, 0.8]])
    v, w = np.array([0.2, -0.1, 0.3]), np.array([0.05, 0.4, -0.2])
    h = 1e-6
    moved = lambda s: transform_points(invert(se3_exp(s * np.r_[v, w])), X)  # noqa: E731
    rate = (moved(h) - moved(-h)) / (2 * h)
    np.testing.assert_allclose(rate, -v - np.cross(w, X), atol=1e-9)


def test_invert_transform_and_adjoint():
    rng = np.random.default_rng(2)
    T = pose_from_rotvec(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)))
    np.testing.assert_allclose(T @ invert(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-14)
    X = rng.normal(size=(5, 7, 3))
    back = transform_points(invert(T), transform_points(T, X))
    np.testing.assert_allclose(back, X, atol=1e-13)
    # Ad(T) xi == (T xi^ T^-1)^vee
    xi = rng.normal(size=6)
    A = adjoint(T[0]) @ xi
    M = T[0] @ twist_matrix(xi) @ invert(T[0])
    np.testing.assert_allclose(A, np.r_[M[:3, 3], M[2, 1], M[0, 2], M[1, 0]], atol=1e-13)


def test_pose_error():
    T_ref = pose_from_rotvec([0.0, 0.0, 0.0], [0, 0, 0])
    T = pose_from_rotvec([0, np.deg2rad(30), 0], [0.003, -0.004, 0])
    t, r = pose_error(T, T_ref)
    assert t == pytest.approx(0.005) and r == pytest.approx(np.deg2rad(30))
    t, r = pose_error(np.stack([T, T_ref]), T)
    np.testing.assert_allclose(t, [0, 0.005], atol=1e-15)
    np.testing.assert_allclose(r, [0, np.deg2rad(30)], atol=1e-15)
    tiny = pose_from_rotvec([1e-9, 0, 0], [0, 0, 0])
    assert pose_error(tiny, T_ref)[1] == pytest.approx(1e-9, rel=1e-6)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-6, 1e-3, 0.5, 2.0, 2.9, 3.1, np.pi])
def test_rotation_matrix_and_vector_are_scipys_to_rounding(angle):
    rng = np.random.default_rng(0)
    for axis in rng.normal(size=(20, 3)):
        rv = angle * axis / np.linalg.norm(axis)
        R = Rotation.from_rotvec(rv).as_matrix()
        np.testing.assert_allclose(rotation_matrix(rv), R, rtol=0, atol=2e-15)
        back = rotation_vector(R)
        if angle < np.pi:  # at pi, u and -u are the same rotation
            np.testing.assert_allclose(back, rv, rtol=0, atol=1e-14)
        np.testing.assert_allclose(rotation_matrix(back), R, rtol=0, atol=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 1e-3, 2e-3, 0.5, 2.0, 3.1, np.pi])
def test_quaternion_and_rotation_vector_are_scipys_bit_for_bit(angle):
    """Each branch of Markley's method (the largest of m00, m11, m22 and the trace) and
    of the angle (series, exact), on rotations and on products of them (R R^T != I by
    an ulp), as the IK's pose residuals compute them."""
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(400, 3))
    R = Rotation.from_rotvec(angle * axes / np.linalg.norm(axes, axis=1, keepdims=True))
    other = Rotation.random(400, random_state=2).as_matrix()
    matrices = np.concatenate([R.as_matrix(), R.as_matrix() @ other @ other.swapaxes(1, 2)])
    for M in matrices:
        scipys = Rotation.from_matrix(M)
        q = quaternion_from_matrix(M)
        assert np.array_equal(q, scipys.as_quat())
        assert np.array_equal(rotation_vector_from_quaternion(q), scipys.as_rotvec())


def test_quaternion_of_a_matrix_scipy_would_correct_is_scipys():
    skewed = np.diag([1.0, 1.0, 1.0 + 1e-9])  # orthonormalized by scipy
    assert np.array_equal(quaternion_from_matrix(skewed), Rotation.from_matrix(skewed).as_quat())
    with pytest.raises(ValueError, match="determinant"):
        quaternion_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError), np.errstate(invalid="ignore"):  # NaN: scipy's error
        quaternion_from_matrix(np.full((3, 3), np.nan))


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match=r"twist must have shape \(\.\.\., 6\)"):
        se3_exp(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        se3_exp(np.full(6, np.nan))
