"""The varying true system (``vsgym.errors.TrueSystemRanges``) and the constant-depth finding."""

import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, ZoomLens
from vsgym.controllers import robustness as rb
from vsgym.controllers.variants import Variant
from vsgym.errors import ErrorRanges, TrueSystem, TrueSystemRanges
from vsgym.freecam import random_start_poses, run_servo
from vsgym.geometry import adjoint
from vsgym.targets import get_target

RANGES = TrueSystemRanges(
    focal=0.1,
    pp=4.0,
    target_points=0.1,
    target_scale=0.1,
    mount_translation=0.005,
    mount_rotation=2.0,
)
CAM = PinholeCamera(128, 64, 64, 128, 128)


def test_zero_ranges_do_not_vary_and_coerce_reads_dicts():
    assert not TrueSystemRanges().varies and RANGES.varies
    assert TrueSystemRanges.coerce(None) == TrueSystemRanges()
    assert TrueSystemRanges.coerce(RANGES) is RANGES
    assert TrueSystemRanges.coerce(RANGES.to_dict()) == RANGES
    assert TrueSystemRanges(mount_rotation=1.0).varies


def test_same_seed_same_draw_different_seeds_different_plants():
    a = RANGES.sample(np.random.default_rng(5), 6)
    b = RANGES.sample(np.random.default_rng(5), 6)
    c = RANGES.sample(np.random.default_rng(6), 6)
    assert a.to_dict() == b.to_dict()
    assert a.focal != c.focal and not np.array_equal(a.point_offsets, c.point_offsets)
    # every value within its range
    for plant in (a, c):
        assert abs(plant.focal) <= 0.1 and max(map(abs, plant.pp)) <= 4.0
        assert np.abs(plant.point_offsets).max() <= 0.1 and abs(plant.scale) <= 0.1
        assert np.abs(plant.mount_translation).max() <= 0.005
        assert np.abs(np.rad2deg(plant.mount_rotvec)).max() <= 2.0


def test_the_stream_after_a_draw_does_not_depend_on_the_ranges():
    r1, r2 = np.random.default_rng(1), np.random.default_rng(1)
    RANGES.sample(r1, 4)
    TrueSystemRanges(focal=0.3).sample(r2, 4)
    assert r1.random() == r2.random()


def test_a_draw_builds_the_true_camera_target_and_mount():
    plant = TrueSystem(
        focal=0.1,
        pp=(2.0, -3.0),
        point_offsets=np.zeros((4, 3)),
        scale=0.5,
        mount_translation=[0.01, 0.0, 0.0],
        mount_rotvec=[0.0, 0.0, np.pi / 2],
    )
    zoom = PinholeCamera(128, 64, 64, 128, 128, zoom=ZoomLens(64, 512, 256))
    true = plant.camera(zoom)
    assert (true.f, true.u0, true.v0) == pytest.approx((140.8, 66.0, 61.0))
    assert true.zoom == zoom.zoom  # the lens is kept
    square = get_target("square").points
    X = plant.points(square)
    c = square.mean(axis=0)
    np.testing.assert_allclose(X - c, 1.5 * (square - c))  # scaled about the centroid
    radius = np.sqrt(((square - c) ** 2).sum(axis=1).mean())
    moved = TrueSystem(point_offsets=np.eye(4, 3)).points(square)
    np.testing.assert_allclose(moved - square, radius * np.eye(4, 3))
    D = plant.mount
    np.testing.assert_allclose(D[:3, 3], [0.01, 0, 0])
    np.testing.assert_allclose(D[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    with pytest.raises(ValueError, match="2 point offsets for a target of 4"):
        TrueSystem(point_offsets=np.zeros((2, 3))).points(square)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"focal": 1.0}, r"true_system focal must be in \[0, 1\)"),
        ({"target_scale": 1.5}, r"true_system target_scale must be in \[0, 1\)"),
        ({"target_points": 0.5}, r"true_system target_points must be in \[0, 0.5\)"),
        ({"mount_rotation": 90.0}, r"true_system mount_rotation must be in \[0, 90\)"),
        ({"pp": -1.0}, "true_system pp must be >= 0"),
        ({"mount_translation": float("nan")}, "true_system mount_translation must be finite"),
    ],
)
def test_bad_ranges_raise_naming_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TrueSystemRanges(**kwargs)


def test_bad_types_and_names_raise():
    with pytest.raises(TypeError, match="true_system focal must be a real number"):
        TrueSystemRanges(focal="0.1")
    with pytest.raises(ValueError, match="true_system name must be one of 'focal'.*'fov'"):
        TrueSystemRanges.coerce({"fov": 0.1})
    with pytest.raises(TypeError, match="true_system must be None, a dict"):
        TrueSystemRanges.coerce(0.1)
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        RANGES.sample(0, 4)
    with pytest.raises(ValueError, match="true_system scale must be > -1"):
        TrueSystem(scale=-1.0)


def test_scaled_ranges_for_out_of_distribution_boxes():
    assert RANGES.scaled(2.0).pp == 8.0 and RANGES.scaled(2.0).mount_rotation == 4.0
    box = ErrorRanges(focal=0.3, depth=0.4).scaled(2.0)
    assert (box.focal, box.depth) == (0.6, 0.8)
    with pytest.raises(ValueError, match="focal_error must be < 1"):
        ErrorRanges(focal=0.6).scaled(2.0)
    with pytest.raises(ValueError, match="error_scale must be > 0"):
        RANGES.scaled(0.0)
    assert box.half_range("depthdist") == box.half_range("depth") == 0.8
    assert box.half_range("focal") == 0.6
    with pytest.raises(ValueError, match="axis must be one of"):
        box.half_range("k1")


def test_mount_offset_twist_map_is_the_adjoint_of_the_rigid_motion():
    """A body twist of the nominal camera frame moves the true camera, D away, by Ad(D^-1)."""
    from vsgym.geometry import integrate_twist, invert, relative_pose_error

    D = RANGES.sample(np.random.default_rng(2), 4).mount
    T_nom = np.eye(4)
    twist = np.array([0.01, -0.02, 0.03, 0.1, -0.05, 0.2])
    h = 1e-6
    T_nom_moved = integrate_twist(T_nom, twist, h)
    # the true camera is rigidly attached: T_true = T_nom D before and after
    D_true = invert(T_nom @ D) @ (T_nom_moved @ D)
    from scipy.spatial.transform import Rotation

    v = D_true[:3, 3] / h
    w = Rotation.from_matrix(D_true[:3, :3]).as_rotvec() / h
    np.testing.assert_allclose(np.concatenate([v, w]), adjoint(invert(D)) @ twist, atol=1e-6)
    assert relative_pose_error(D)[0] > 0


def test_constant_depth_succeeds_where_per_point_depths_fail_on_the_square():
    """The issue's finding, in the free-camera loop: on the square's depth direction
    (+1, -1, -1, +1) the mean nominal depth is exact, so textbook IBVS with one constant
    depth converges from every start, while the per-point depths (estimated, desired)
    converge from none, whatever the focal error. A regression of the baseline family
    (a constant depth that is not the mean, a per-point model that loses its errors)
    breaks one of the two."""
    square = get_target("square")
    cam = PinholeCamera(800, 400, 400, 800, 800)
    uv, depth, _ = rb.goal_image(cam, square)
    starts = random_start_poses(
        np.random.default_rng(0), square, cam, 6, translation_std=0.05,
        max_tilt=np.deg2rad(10), max_roll=np.deg2rad(30),
    )  # fmt: skip
    for focal in (-0.4, 0.4):
        model = rb.nominal_model(cam, depth, {"focal": focal})
        for e in (-0.4, 0.4):
            z_hat = depth * (1 + e * np.array([1.0, -1.0, -1.0, 1.0]))
            for name, expected in (("constant", 6), ("estimated", 0), ("desired", 0)):
                ibvs = Variant("points", "current", name).controller(model.camera, uv, z_hat)
                run = run_servo(ibvs, cam, square, starts, max_iter=1500)
                assert int(run.converged.sum()) == expected, (focal, e, name)
