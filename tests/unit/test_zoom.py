import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera, ZoomLens
from vsgym.controllers import IBVS, make_features
from vsgym.controllers.malis2003 import Malis2003Config, run_malis2003
from vsgym.controllers.zoom import BorderSizeZoom
from vsgym.freecam import run_servo
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

LENS = ZoomLens(400, 4000, 50)
LAW = BorderSizeZoom(800, 600, LENS, size_band=(0.3, 0.5), margin=0.05, gain=1.0)


def square(center, half):
    c = np.asarray(center, dtype=float)
    return c + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]])


def test_size_inside_the_band_and_away_from_the_border_holds_the_focal():
    uv = square((400, 300), 0.2 * 600)  # size 0.4 of the height
    assert LAW.target_size(uv) == pytest.approx(0.4)
    assert LAW(uv[None], np.array([1000.0]), 1.0)[0] == 1000.0


def test_small_target_zooms_in_towards_the_band_within_the_rate():
    uv = square((400, 300), 0.1 * 600)  # size 0.2 < 0.3
    np.testing.assert_allclose(LAW.goal_focal(uv[None], np.array([1000.0])), 1500.0)
    assert LAW(uv[None], np.array([1000.0]), 1.0)[0] == 1050.0  # max_rate 50 px/s
    fast = BorderSizeZoom(800, 600, ZoomLens(400, 4000), size_band=(0.3, 0.5), gain=1.0)
    assert fast(uv[None], np.array([1000.0]), 1.0)[0] == pytest.approx(1500.0)
    assert fast(uv[None], np.array([3000.0]), 1.0)[0] == 4000.0  # lens range


def test_large_target_and_border_zoom_out():
    big = square((400, 300), 0.35 * 600)  # size 0.7 > 0.5
    assert LAW(big[None], np.array([1000.0]), 1.0)[0] == 950.0
    near = square((700, 300), 0.1 * 600) + [[60, 0]] * 4  # size 0.2, a point at u = 820 > 800
    goal = LAW.goal_focal(near[None], np.array([1000.0]))[0]
    assert goal < 1000.0  # visibility first, although the target is small
    # after the zoom-out, every point is `margin` inside the border
    scaled = [400, 300] + goal / 1000.0 * (near - [400, 300])
    assert scaled[:, 0].max() == pytest.approx(800 - 0.05 * 600)


def test_zooming_in_stops_at_the_wider_margin():
    uv = square((600, 300), 0.05 * 600)  # small, off-centre: u max 630
    goal = LAW.goal_focal(uv[None], np.array([1000.0]))[0]
    c = goal / 1000.0
    assert 1 < c < 0.3 / 0.1
    assert 400 + c * (630 - 400) == pytest.approx(800 - 0.2 * 600)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"size_band": (0.6, 0.5)}, "size_band must satisfy"),
        ({"margin": 0.6}, r"margin must be in \[0, 0.5\)"),
        ({"zoom_in_margin": 0.01}, "zoom_in_margin must be in"),
        ({"gain": 0.0}, "gain must be > 0"),
        ({"lens": (400, 4000)}, "lens must be a ZoomLens"),
        ({"width": 0}, "width must be > 0"),
    ],
)
def test_bad_zoom_arguments(kwargs, message):
    args = {"width": 800, "height": 600, "lens": LENS, **kwargs}
    with pytest.raises((ValueError, TypeError), match=message):
        BorderSizeZoom(**args)


class Recorder:
    """Zero-error test double: records the pixels it is given, moves slowly along z."""

    def __init__(self):
        self.seen = []

    def twist(self, uv, true_depth=None, runs=None):
        self.seen.append(uv.copy())
        tw = np.zeros(uv.shape[:-2] + (6,))
        tw[..., 2] = 0.001
        return tw, uv.reshape(len(uv), -1)


@pytest.mark.parametrize(
    "camera",
    [
        PinholeCamera(800, 390, 410, 800, 800, skew=0.02, aspect=1.1),
        UnifiedCamera(500, 300, 300, 600, 600, 1.5),
    ],
    ids=["pinhole", "unified"],
)
def test_zoom_hook_images_with_the_new_focal(camera):
    tgt = get_target("square")
    starts = np.stack([pose_from_rotvec([0, 0, 0.1], [0.05, 0, -0.2]), np.eye(4)])
    zoom = lambda uv, f, dt: f * (1.0 + 0.01 * dt)  # noqa: E731
    rec = Recorder()
    res = run_servo(rec, camera, tgt, starts, max_iter=5, zoom=zoom)
    np.testing.assert_allclose(res.focal[:, 0], camera.f * 1.01 ** np.arange(6))
    np.testing.assert_allclose(res.final_focal, [camera.f * 1.01**5, camera.f])  # run 1 at goal
    for k, uv in enumerate(rec.seen):
        T = starts[0] @ pose_from_rotvec(np.zeros(3), [0, 0, 0.001 * k])
        X = transform_points(invert(T), tgt.points)
        expected, _ = camera.with_focal(camera.f * 1.01**k).project(X)
        np.testing.assert_allclose(uv[0], expected, atol=1e-9)


def test_without_zoom_nothing_changes():
    tgt = get_target("square")
    cam = PinholeCamera(800, 400, 400, 800, 800)
    X = transform_points(invert(tgt.desired_pose), tgt.points)
    uv, _ = cam.project(X)
    ctrl = IBVS(make_features("points", cam), uv, X[:, 2])
    start = pose_from_rotvec([0, 0, 0.1], [0.05, 0, 0])
    res = run_servo(ctrl, cam, tgt, start)
    assert res.focal is None and res.final_focal is None
    hold = run_servo(ctrl, cam, tgt, start, zoom=lambda uv, f, dt: f)
    np.testing.assert_allclose(hold.final_poses, res.final_poses, atol=1e-15)
    np.testing.assert_array_equal(hold.focal[:, 0], 800.0)


@pytest.mark.parametrize(
    "zoom, message",
    [
        (lambda uv, f, dt: -f, "finite focal lengths > 0"),
        (lambda uv, f, dt: f[:0], "finite focal lengths > 0"),
        (lambda uv, f, dt: 10 * f, r"zoom left the lens range \[400.0, 4000.0\]"),
    ],
)
def test_zoom_returning_garbage_raises(zoom, message):
    tgt = get_target("square")
    camera = PinholeCamera(800, 400, 400, 800, 800, zoom=LENS)
    start = pose_from_rotvec([0, 0, 0.1], [0.05, 0, -0.2])
    with pytest.raises(ValueError, match=message):
        run_servo(Recorder(), camera, tgt, start, zoom=zoom)


def test_section7_experiment_converges_while_zooming():
    """Malis 2003 sec. 7: f_hat = 600 px against a true focal of 1670 -> ~2600 px."""
    run = run_malis2003()
    s = run.summary()
    assert s["converged"] and s["f_hat_px"] == 600.0
    assert s["final_translation_error_m"] < 1e-3 and s["final_rotation_error_deg"] < 0.1
    assert s["initial_translation_error_m"] == pytest.approx(0.35)
    f = run.focal
    assert f[0] == 1670.0 and f.max() - f.min() > 800  # the focal really changes
    assert np.count_nonzero(np.diff(f)) > 20
    assert not run.points_left_image
    # the same start without the zoom law loses points off the image (yet converges)
    fixed = run_malis2003(Malis2003Config(zoom=False))
    assert fixed.points_left_image and np.all(fixed.focal == 1670.0)


def test_experiment_config_is_checked():
    with pytest.raises(ValueError, match="f0=100.0 is outside the lens range"):
        Malis2003Config(f0=100.0)
    with pytest.raises(ValueError, match="f_hat must be > 0"):
        Malis2003Config(f_hat=-600.0)


@pytest.mark.parametrize("features", ["invariant", "points"])
def test_random_focal_at_every_iteration(features):
    """Only the invariant error ignores a focal that jumps at every iteration (never f*)."""
    tgt = get_target("malis7")
    rng = np.random.default_rng(0)
    jump = lambda uv, f, dt: rng.uniform(2200.0, 3400.0, size=f.shape)  # noqa: E731
    ref = PinholeCamera(2000, 384, 288, 768, 576)
    X = transform_points(invert(tgt.desired_pose), tgt.points)
    uv_star, _ = ref.project(X)
    nominal = PinholeCamera(1500, 384, 288, 768, 576)
    ctrl = IBVS(make_features(features, nominal), uv_star, X[:, 2], gain=0.2, depth="desired")
    start = tgt.desired_pose @ pose_from_rotvec(np.deg2rad([2, -4, 5]), [0.04, -0.02, 0.05])
    res = run_servo(ctrl, ref, tgt, start, zoom=jump, max_iter=600)
    assert np.ptp(res.focal[:, 0][np.isfinite(res.focal[:, 0])]) > 800
    if features == "invariant":
        assert res.status[0] == "converged"
        assert res.translation_error[0] < 1e-3 and res.rotation_error[0] < np.deg2rad(0.1)
    else:  # the apparent scale keeps lying: the camera backs off, far from the goal
        assert res.status[0] != "converged" and res.translation_error[0] > 0.05
