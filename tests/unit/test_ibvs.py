import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers import (
    DEPTH_MODES,
    IBVS,
    INTERACTION_MODES,
    AdaptiveGain,
    as_gain,
    make_features,
)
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


def test_as_gain_reads_a_number_or_visp_text():
    assert as_gain(2) == 2.0 and as_gain("0.5") == 0.5
    assert as_gain("24:3") == AdaptiveGain(24.0, 3.0, 30.0)  # ViSP's order, default slope
    g = AdaptiveGain(24.0, 3.0, 12.5)
    assert as_gain(str(g)) == g and str(g) == "24:3:12.5" and as_gain(g) is g
    for bad in ("fast", "1:2:3:4", "", "0", "-1", "nan", "3:24"):
        with pytest.raises(ValueError, match="gain"):
            as_gain(bad)
    with pytest.raises(TypeError, match="gain must be a real number"):
        as_gain(True)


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


def _pinv_cases():
    rng = np.random.default_rng(3)
    full = rng.normal(size=(200, 8, 6))
    # rank 4 members, a zero column, a tiny singular value under the cutoff, and a
    # member above the normal equations' condition bound: all take the SVD fallback
    deficient = rng.normal(size=(20, 8, 4)) @ rng.normal(size=(20, 4, 6))
    zero_col = rng.normal(size=(1, 8, 6))
    zero_col[..., 2] = 0.0
    u, _, vt = np.linalg.svd(rng.normal(size=(2, 8, 6)), full_matrices=False)
    tiny = u @ (np.array([1, 1, 1, 1, 1, 1e-8])[:, None] * vt)
    ill = u @ (np.array([1, 1, 1, 1, 1, 1e-4])[:, None] * vt)
    return {
        "full-rank": full,
        "rank-deficient": deficient,
        "mixed": np.concatenate([full[:10], deficient[:5], tiny, ill, full[10:20]]),
        "zero-column": zero_col,
        "single": full[0],
        # a large stack, every kind mixed in
        "mixed-large": np.concatenate([full[:60], deficient, tiny, ill, zero_col]),
    }


@pytest.mark.parametrize(
    "case", ["full-rank", "rank-deficient", "mixed", "zero-column", "single", "mixed-large"]
)
def test_fast_pseudo_inverse_equals_numpy_pinv(case):
    from vsgym.controllers.ibvs import PINV_THRESHOLD, pseudo_inverse, pseudo_inverse_apply

    L = _pinv_cases()[case]
    ref = np.linalg.pinv(L, rcond=PINV_THRESHOLD)
    P = pseudo_inverse(L)
    assert P.shape == ref.shape
    np.testing.assert_allclose(P, ref, rtol=0, atol=1e-9)
    e = np.random.default_rng(4).normal(size=L.shape[:-1])
    v = pseudo_inverse_apply(L, e)
    np.testing.assert_allclose(v, (ref @ e[..., None])[..., 0], rtol=0, atol=1e-9)


def test_a_members_pseudo_inverse_does_not_depend_on_its_stack():
    """L^+ e of one member is the same bits alone as in a stack of any size."""
    from vsgym.controllers.ibvs import pseudo_inverse_apply

    L = _pinv_cases()["mixed-large"]
    e = np.random.default_rng(6).normal(size=L.shape[:-1])
    stacked = pseudo_inverse_apply(L, e)
    for i in range(0, len(L), 7):
        np.testing.assert_array_equal(
            pseudo_inverse_apply(L[i : i + 1], e[i : i + 1])[0], stacked[i]
        )


def test_fast_pseudo_inverse_keeps_the_cutoff_of_a_large_rcond():
    from vsgym.controllers.ibvs import pseudo_inverse

    u, _, vt = np.linalg.svd(np.random.default_rng(5).normal(size=(8, 6)), full_matrices=False)
    L = u @ (np.array([1, 1, 1, 1, 1, 0.05])[:, None] * vt)  # cond 20, kept by rcond 1e-6
    np.testing.assert_allclose(pseudo_inverse(L, 0.1), np.linalg.pinv(L, rcond=0.1), atol=1e-12)
    assert np.linalg.matrix_rank(pseudo_inverse(L, 0.1)) == 5
