import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers import DEPTH_MODES, IBVS, INTERACTION_MODES, AdaptiveGain, make_features
from vsgym.freecam import random_start_poses, run_servo
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

PINHOLE = PinholeCamera(800, 400, 400, 800, 800)
FISHEYE = UnifiedCamera(500, 300, 300, 600, 600, 1.71)


def make_ibvs(camera, target, **kw):
    X = transform_points(invert(target.desired_pose), target.points)
    uv, _ = camera.project(X)
    return IBVS(make_features("points", camera), uv, camera.depth(X), **kw)


def test_zero_error_gives_zero_twist():
    tgt = get_target("tahri6")
    ctrl = make_ibvs(PINHOLE, tgt)
    v, e = ctrl.twist(ctrl.uv_star, ctrl.depth_star)
    np.testing.assert_allclose(v, 0, atol=1e-15)
    np.testing.assert_allclose(e, 0, atol=1e-15)


@pytest.mark.parametrize("camera", [PINHOLE, FISHEYE], ids=["pinhole", "unified"])
@pytest.mark.parametrize("interaction", INTERACTION_MODES)
@pytest.mark.parametrize("depth", DEPTH_MODES)
def test_converges_from_moderate_starts(camera, interaction, depth):
    tgt = get_target("square")
    starts = random_start_poses(np.random.default_rng(0), tgt, camera, 12)
    ctrl = make_ibvs(camera, tgt, interaction=interaction, depth=depth)
    res = run_servo(ctrl, camera, tgt, starts, max_iter=400, record=False)
    assert res.converged.all(), res.status
    assert (res.translation_error < 1e-3).all()
    assert (res.rotation_error < np.deg2rad(0.1)).all()


def test_error_decays_exponentially_near_the_goal():
    """With the current L and true depths, e(k+1) = (1 - lambda) e(k) to first order."""
    tgt = get_target("tahri6")
    start = tgt.desired_pose @ pose_from_rotvec([0.002, -0.001, 0.003], [0.002, 0.001, -0.003])
    res = run_servo(make_ibvs(PINHOLE, tgt, gain=0.1), PINHOLE, tgt, start, max_iter=5)
    e = np.linalg.norm(res.errors[:, 0], axis=-1)
    np.testing.assert_allclose(e[1:] / e[:-1], 0.9, rtol=2e-3)


def test_estimated_depth_is_exact_for_a_fronto_parallel_target():
    tgt = get_target("square")
    ctrl = make_ibvs(PINHOLE, tgt, depth="estimated")
    X = transform_points(invert(pose_from_rotvec([0, 0, 0.4], [0.05, -0.02, -0.3])), tgt.points)
    uv, _ = PINHOLE.project(X)
    np.testing.assert_allclose(ctrl.depth_estimate(uv), X[:, 2], rtol=0.02)


def test_adaptive_gain_follows_visp_formula():
    g = AdaptiveGain(4.0, 0.4, 30.0)
    e0 = np.zeros((1, 8))
    assert g(e0)[0] == pytest.approx(4.0)
    assert g(np.full((1, 8), 100.0))[0] == pytest.approx(0.4)
    h = 1e-7  # slope at zero of the infinity norm
    assert (g(np.full((1, 8), h))[0] - 4.0) / h == pytest.approx(-30.0, rel=1e-4)
    e = np.array([[0.1, -0.3, 0.2]])
    assert g(e)[0] == pytest.approx(3.6 * np.exp(-30 * 0.3 / 3.6) + 0.4)
    with pytest.raises(ValueError, match="gain_zero must be >= gain_inf"):
        AdaptiveGain(0.1, 0.4, 1.0)


def test_adaptive_gain_speeds_up_the_final_convergence():
    tgt = get_target("tahri6")
    starts = random_start_poses(np.random.default_rng(3), tgt, PINHOLE, 8)
    fixed = run_servo(make_ibvs(PINHOLE, tgt, gain=0.1), PINHOLE, tgt, starts, record=False)
    adaptive = run_servo(
        make_ibvs(PINHOLE, tgt, gain=AdaptiveGain(0.8, 0.1, 2.0)),
        PINHOLE,
        tgt,
        starts,
        record=False,
    )
    assert fixed.converged.all() and adaptive.converged.all()
    assert adaptive.iterations.mean() < 0.5 * fixed.iterations.mean()


def test_bad_arguments_name_the_value():
    tgt = get_target("square")
    with pytest.raises(ValueError, match="interaction must be one of 'current', 'desired', 'mean'"):
        make_ibvs(PINHOLE, tgt, interaction="both")
    with pytest.raises(ValueError, match="depth must be one of"):
        make_ibvs(PINHOLE, tgt, depth="oracle")
    with pytest.raises(ValueError, match="gain must be > 0"):
        make_ibvs(PINHOLE, tgt, gain=-0.1)
    ctrl = make_ibvs(PINHOLE, tgt)
    with pytest.raises(ValueError, match="NaN"):
        ctrl.twist(np.full((4, 2), np.nan), np.ones(4))
    with pytest.raises(ValueError, match="needs the true depths"):
        ctrl.twist(ctrl.uv_star)
    with pytest.raises(ValueError, match=r"uv must have shape \(\.\.\., 4, 2\)"):
        ctrl.twist(np.zeros((3, 2)), np.ones(3))
    with pytest.raises(ValueError, match="features must be one of 'points'"):
        make_features("lines", PINHOLE)
