"""Every point interaction matrix against finite differences of its feature."""

import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers import PointFeatures, point_interaction, unified_point_interaction
from vsgym.controllers.finite_difference import interaction_error, numerical_interaction
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

TOL = 1e-5


def random_views(target, n, seed):
    """Target points in the frames of n random cameras looking at it."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = pose_from_rotvec(rng.uniform(-0.3, 0.3, 3), rng.normal(0, 0.15, 3))
        yield transform_points(invert(T), target.points)


def pinhole_feature(X):
    return (X[:, :2] / X[:, 2:]).ravel()


def unified_feature(xi):
    def f(X):
        d = X[:, 2] + xi * np.linalg.norm(X, axis=1)
        return (X[:, :2] / d[:, None]).ravel()

    return f


@pytest.mark.parametrize("target", ["square", "tahri6", "tahri4", "malis7"])
def test_point_interaction_matches_finite_differences(target):
    for X in random_views(get_target(target), 5, seed=1):
        L = point_interaction(X[:, :2] / X[:, 2:], X[:, 2])
        assert L.shape == (2 * len(X), 6)
        assert interaction_error(L, numerical_interaction(pinhole_feature, X)) < TOL


@pytest.mark.parametrize("xi", [0.0, 0.5, 1.0, 1.71, 2.0])
@pytest.mark.parametrize("target", ["square", "tahri6"])
def test_unified_point_interaction_matches_finite_differences(xi, target):
    for X in random_views(get_target(target), 5, seed=2):
        f = unified_feature(xi)
        L = unified_point_interaction(f(X).reshape(-1, 2), np.linalg.norm(X, axis=1), xi)
        assert interaction_error(L, numerical_interaction(f, X)) < TOL


def test_unified_with_xi_zero_is_the_classic_matrix():
    X = next(random_views(get_target("tahri6"), 1, seed=3))
    m = X[:, :2] / X[:, 2:]
    np.testing.assert_allclose(
        unified_point_interaction(m, np.linalg.norm(X, axis=1), 0.0),
        point_interaction(m, X[:, 2]),
        atol=1e-12,
    )


def test_finite_difference_check_catches_a_wrong_sign_or_term():
    """The check is sharp: flipping the sign of any non-zero entry, or dropping it, fails."""
    X = next(random_views(get_target("tahri6"), 1, seed=4))
    L = point_interaction(X[:, :2] / X[:, 2:], X[:, 2])
    L_num = numerical_interaction(pinhole_feature, X)
    for i, j in zip(*np.nonzero(np.abs(L) > 1e-9)):
        for wrong in (-L[i, j], 0.0):
            mutant = L.copy()
            mutant[i, j] = wrong
            assert interaction_error(mutant, L_num) > TOL, (i, j)


@pytest.mark.parametrize(
    "camera",
    [
        PinholeCamera(800, 410, 390, 800, 800, aspect=1.05, skew=0.01),
        UnifiedCamera(500, 300, 300, 600, 600, 1.71),
    ],
)
def test_point_features_from_pixels(camera):
    """The feature set's matrix (from pixels and the model's depth) against finite differences."""
    feats = PointFeatures(camera)
    for X in random_views(get_target("tahri6"), 3, seed=5):
        uv, _ = camera.project(X)
        L = feats.interaction(uv, camera.depth(X))
        L_num = numerical_interaction(lambda Y: feats.value(camera.project(Y)[0]), X)
        assert interaction_error(L, L_num) < TOL


def test_batched_matrices_equal_single_ones():
    views = np.stack(list(random_views(get_target("malis7"), 4, seed=6)))
    cam = PinholeCamera(800, 400, 400, 800, 800)
    feats = PointFeatures(cam)
    uv, _ = cam.project(views)
    L = feats.interaction(uv, views[..., 2])
    for b in range(4):
        np.testing.assert_allclose(L[b], feats.interaction(uv[b], views[b, :, 2]), atol=1e-15)


def test_bad_depths_raise():
    feats = PointFeatures(PinholeCamera(800, 400, 400, 800, 800))
    with pytest.raises(ValueError, match="depth estimates must be > 0"):
        feats.interaction(np.zeros((3, 2)), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="NaN"):
        feats.value(np.array([[np.nan, 1.0]]))
