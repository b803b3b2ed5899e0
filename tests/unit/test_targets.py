import numpy as np
import pytest

from vsgym.cameras import PinholeCamera
from vsgym.geometry import invert, transform_points
from vsgym.targets import TARGET_NAMES, Target, get_target, random_target

CAM = PinholeCamera(800, 400, 400, 800, 800)


def test_paper_targets():
    assert set(TARGET_NAMES) == {"square", "tahri6", "tahri4", "malis7"}
    sizes = {"square": 4, "tahri6": 6, "tahri4": 4, "malis7": 7}
    for name in TARGET_NAMES:
        t = get_target(name)
        assert t.n_points == sizes[name] and t.points.shape == (sizes[name], 3)
        assert (t.points[:, 2] > 0.5).all()  # in front of the desired camera
        # the default goal sees every point with the default 800x800 camera
        X = transform_points(invert(t.desired_pose), t.points)
        assert CAM.visible(X).all(), name
    assert get_target("square").coplanar
    for name in ("tahri6", "tahri4", "malis7"):
        assert not get_target(name).coplanar
    # Tahri eq. (40): a 0.8 m square at 1 m
    np.testing.assert_allclose(np.ptp(get_target("square").points, axis=0), [0.8, 0.8, 0])


def test_targets_are_immutable():
    t = get_target("square")
    with pytest.raises(ValueError):
        t.points[0, 0] = 3.0


def test_unknown_target_names_the_choices():
    with pytest.raises(ValueError, match="'square', 'tahri6'"):
        get_target("cube")


def test_random_targets_are_seeded():
    a = random_target(np.random.default_rng(5), 6)
    b = random_target(np.random.default_rng(5), 6)
    np.testing.assert_array_equal(a.points, b.points)
    assert not a.coplanar
    flat = random_target(np.random.default_rng(5), 5, coplanar=True, depth=2.0)
    assert flat.coplanar and np.all(flat.points[:, 2] == 2.0)
    with pytest.raises(TypeError, match="Generator"):
        random_target(5)
    with pytest.raises(ValueError, match="n_points must be >= 3"):
        random_target(np.random.default_rng(0), 2)


def test_target_validation():
    with pytest.raises(ValueError, match="N >= 3"):
        Target("two", np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        Target("nan", np.full((3, 3), np.nan))
