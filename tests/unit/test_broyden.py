"""The on-line corrected interaction matrix (Broyden's update)."""

import numpy as np
import pytest

from vsgym.cameras import PinholeCamera
from vsgym.controllers import IBVS, PointFeatures
from vsgym.controllers.broyden import BroydenCorrection
from vsgym.controllers.variants import parse_variant
from vsgym.geometry import pose_from_rotvec, transform_points
from vsgym.targets import get_target


def test_the_full_update_is_the_secant_condition_and_keeps_the_other_directions():
    rng = np.random.default_rng(0)
    L, e0 = rng.normal(size=(8, 6)), rng.normal(size=8)
    b = BroydenCorrection(rate=1.0)
    J0 = b.jacobian(e0, L)
    assert np.array_equal(J0, L)  # no correction before any motion
    dx, de = rng.normal(size=6), rng.normal(size=8)
    b.moved(dx)
    L1 = L + 0.1 * rng.normal(size=(8, 6))  # the model's matrix at the new features
    J1 = b.jacobian(e0 + de, L1)
    np.testing.assert_allclose((J1 - L1 + L) @ dx, de, atol=1e-12)  # J0 + D maps dx onto de
    w = rng.normal(size=6)
    w -= (w @ dx) / (dx @ dx) * dx  # orthogonal to the motion: nothing learned there
    np.testing.assert_allclose((J1 - L1) @ w, 0.0, atol=1e-12)
    b.reset()
    assert np.array_equal(b.jacobian(e0, L), L)


def test_a_step_without_motion_teaches_nothing():
    rng = np.random.default_rng(1)
    L, e = rng.normal(size=(8, 6)), rng.normal(size=8)
    b = BroydenCorrection()
    b.jacobian(e, L)
    b.moved(np.zeros(6))
    assert np.array_equal(b.jacobian(e + 1.0, L), L)
    b.jacobian(e, L)  # no moved() call: the next step learns nothing either
    assert np.array_equal(b.jacobian(e + 1.0, L), L)


def _square_loop(rotation_deg: float, correct: bool, steps: int = 400) -> float:
    """The point law on the square with the camera mounted turned about its optical axis.

    The controller's twists are realised in a frame turned by ``rotation_deg``: Q =
    L_hat^+ L Ad has eigenvalues cos(a) +- i sin(a) in the image plane, unstable past 90
    deg. Returns the final feature error norm.
    """
    target = get_target("square")
    cam = PinholeCamera(f=800.0, u0=320.0, v0=240.0, width=640, height=480)
    goal = pose_from_rotvec([0, 0, 0], [0, 0, 0.5])
    pose = pose_from_rotvec([0.0, 0.0, 0.3], [0.03, -0.02, 0.5])
    star = transform_points(np.linalg.inv(goal), target.points)
    ibvs = IBVS(
        PointFeatures(cam), cam.project(star)[0], cam.depth(star), gain=0.2, depth="desired"
    )
    a = np.deg2rad(rotation_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    b = BroydenCorrection(rate=1.0)
    for _ in range(steps):
        uv = cam.project(transform_points(np.linalg.inv(pose), target.points))[0]
        e, L = ibvs.error_and_interaction(uv)
        v = ibvs.law(e, b.jacobian(e, L) if correct else L, uv)
        b.moved(v)
        turned = np.concatenate((R @ v[:3], R @ v[3:]))  # the true camera's motion
        pose = pose @ pose_from_rotvec(turned[3:], turned[:3])
    uv = cam.project(transform_points(np.linalg.inv(pose), target.points))[0]
    return float(np.linalg.norm(ibvs.error_and_interaction(uv)[0]))


def test_the_correction_closes_a_loop_whose_q_is_unstable():
    """A hand-eye rotation of 120 deg about the optical axis makes eig(Q) unstable; the
    corrected law learns the turned image motion and converges."""
    assert _square_loop(0.0, correct=False) < 1e-8  # the plant as modelled
    start = _square_loop(120.0, correct=False, steps=0)
    assert _square_loop(120.0, correct=False, steps=60) > start  # the model law diverges
    assert _square_loop(120.0, correct=True) < 1e-6 * start


@pytest.mark.parametrize("rate", [0.0, 1.5, float("nan")])
def test_a_bad_rate_is_refused(rate):
    with pytest.raises(ValueError, match="rate"):
        BroydenCorrection(rate)
    with pytest.raises(TypeError, match="rate"):
        BroydenCorrection("0.5")


def test_the_broyden_variant_starts_as_the_current_law():
    from vsgym.controllers import robustness as rb

    v = parse_variant("points/broyden/constant@8")
    assert (v.name, v.model_interaction) == ("points/broyden/constant@8", "current")
    assert v.local_class == parse_variant("points/current/constant").local_class
    assert v.env_kwargs()["base_interaction"] == "broyden"
    # its eig(Q) map is the current law's; the free-camera loop would not be its own
    cam = PinholeCamera(f=800.0, u0=320.0, v0=240.0, width=640, height=480)
    x, y = rb.parse_axis("focal:-0.6:0.6"), rb.parse_axis("depthdist:-0.4:0.4")
    square = get_target("square")
    ours = rb.robustness_map(v, cam, square, x, y, grid=3, empirical=False)
    current = parse_variant("points/current/constant")
    theirs = rb.robustness_map(current, cam, square, x, y, grid=3, empirical=False)
    np.testing.assert_array_equal(ours.margin, theirs.margin)
    with pytest.raises(ValueError, match="episodes"):
        rb.robustness_map(v, cam, square, x, y, grid=3)
