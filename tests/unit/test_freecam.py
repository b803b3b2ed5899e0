import numpy as np
import pytest

from vsgym.cameras import PinholeCamera
from vsgym.controllers import IBVS, make_features
from vsgym.freecam import STATUSES, FreeCamera, random_start_poses, run_servo
from vsgym.geometry import integrate_twist, invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

CAM = PinholeCamera(800, 400, 400, 800, 800)


def ibvs(target, **kw):
    X = transform_points(invert(target.desired_pose), target.points)
    uv, _ = CAM.project(X)
    return IBVS(make_features("points", CAM), uv, CAM.depth(X), **kw)


class ConstantController:
    """A test double returning a fixed twist."""

    def __init__(self, twist):
        self.value = np.asarray(twist, dtype=float)

    def twist(self, uv, true_depth=None, runs=None):
        return np.broadcast_to(self.value, uv.shape[:-2] + (6,)).copy(), uv.reshape(len(uv), -1)


def test_step_is_the_exact_exponential_and_respects_the_mask():
    poses = pose_from_rotvec(np.zeros((3, 3)), np.zeros((3, 3)))
    sim = FreeCamera(poses)
    tw = np.array([[0.1, 0, 0, 0, 0, 0.5], [0, 0.2, 0, 0.3, 0, 0]])
    sim.step(tw, 0.5, runs=np.array([True, False, True]))
    np.testing.assert_allclose(sim.poses[0], integrate_twist(poses[0], tw[0], 0.5))
    np.testing.assert_array_equal(sim.poses[1], poses[1])
    np.testing.assert_allclose(sim.poses[2], integrate_twist(poses[2], tw[1], 0.5))


def test_batched_runs_equal_single_runs():
    tgt = get_target("tahri6")
    starts = random_start_poses(np.random.default_rng(7), tgt, CAM, 6, translation_std=0.3)
    batch = run_servo(ibvs(tgt), CAM, tgt, starts, max_iter=300)
    for b in range(6):
        one = run_servo(ibvs(tgt), CAM, tgt, starts[b], max_iter=300)
        assert one.status[0] == batch.status[b]
        assert one.iterations[0] == batch.iterations[b]
        np.testing.assert_allclose(one.final_poses[0], batch.final_poses[b], atol=1e-12)
        n = one.iterations[0]
        np.testing.assert_allclose(one.twists[:n, 0], batch.twists[:n, b], atol=1e-12)


def test_run_statuses():
    tgt = get_target("square")
    start = pose_from_rotvec([0, 0, 0.1], [0.05, 0, 0])
    assert run_servo(ConstantController(np.zeros(6)), CAM, tgt, start).status[0] == "local_minimum"
    assert (
        run_servo(ConstantController(np.full(6, np.nan)), CAM, tgt, start).status[0] == "diverged"
    )
    # flying backwards through the target: points end up behind the camera
    res = run_servo(ConstantController([0, 0, 0.05, 0, 0, 0]), CAM, tgt, start, max_iter=100)
    assert res.status[0] == "diverged" and res.iterations[0] == 20
    res = run_servo(ibvs(tgt), CAM, tgt, start, max_iter=3)
    assert res.status[0] == "max_iter" and res.iterations[0] == 3
    assert run_servo(ibvs(tgt), CAM, tgt, start).status[0] == "converged"
    assert set(STATUSES) == {"converged", "local_minimum", "diverged", "max_iter"}


def test_trajectories_are_recorded_and_padded():
    tgt = get_target("square")
    starts = np.stack([pose_from_rotvec([0, 0, 0.1], [0.05, 0, 0]), np.eye(4)])
    res = run_servo(ibvs(tgt), CAM, tgt, starts)
    n = res.iterations
    assert n[1] == 0 and res.status[1] == "converged"
    assert res.uv.shape == (n.max() + 1, 2, 4, 2)
    assert res.twists.shape == (n.max(), 2, 6) and res.errors.shape == (n.max(), 2, 8)
    assert np.isnan(res.twists[:, 1]).all() and np.isfinite(res.twists[:, 0]).all()
    assert res.pose_errors[-1, 0, 0] < 1e-3


def test_pixel_noise_is_seeded():
    tgt = get_target("square")
    start = pose_from_rotvec([0, 0, 0.1], [0.05, 0, 0])
    runs = [
        run_servo(
            ibvs(tgt), CAM, tgt, start, pixel_noise=0.5, rng=np.random.default_rng(1), max_iter=50
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].final_poses, runs[1].final_poses)
    with pytest.raises(TypeError, match="needs rng"):
        run_servo(ibvs(tgt), CAM, tgt, start, pixel_noise=0.5)


def test_batches_servoed_together_get_the_noise_they_get_apart():
    """One generator per batch of runs: servoed together, each batch ends bit for bit as alone."""
    tgt = get_target("tahri6")
    starts = random_start_poses(np.random.default_rng(7), tgt, CAM, 10, translation_std=0.3)
    cuts, seeds = [(0, 4), (4, 7), (7, 10)], [11, 12, 13]
    kw = dict(pixel_noise=0.5, max_iter=300, record=False)
    apart = [
        run_servo(ibvs(tgt), CAM, tgt, starts[a:b], rng=np.random.default_rng(s), **kw)
        for (a, b), s in zip(cuts, seeds)
    ]
    rngs = [g for (a, b), s in zip(cuts, seeds) for g in [np.random.default_rng(s)] * (b - a)]
    together = run_servo(ibvs(tgt), CAM, tgt, starts, rng=rngs, **kw)
    assert len(set(together.iterations)) > 1  # runs end at different iterations
    np.testing.assert_array_equal(together.status, np.concatenate([r.status for r in apart]))
    np.testing.assert_array_equal(
        together.iterations, np.concatenate([r.iterations for r in apart])
    )
    np.testing.assert_array_equal(
        together.final_poses, np.concatenate([r.final_poses for r in apart])
    )
    with pytest.raises(TypeError, match="one per run"):
        run_servo(ibvs(tgt), CAM, tgt, starts, rng=rngs[:3], **kw)


def test_random_start_poses():
    tgt = get_target("malis7")
    a = random_start_poses(np.random.default_rng(3), tgt, CAM, 20)
    b = random_start_poses(np.random.default_rng(3), tgt, CAM, 20)
    np.testing.assert_array_equal(a, b)
    X = transform_points(invert(a), tgt.points)
    assert CAM.visible(X).all()
    with pytest.raises(ValueError, match="no start pose"):
        random_start_poses(np.random.default_rng(0), tgt, CAM, 1, min_depth=5.0, max_tries=50)


def test_per_run_goals_and_references():
    """Each run of a batch may have its own desired pose and reference image."""
    tgt = get_target("square")
    rng = np.random.default_rng(11)
    goals = random_start_poses(rng, tgt, CAM, 5, translation_std=0.05)
    starts = np.stack(
        [g @ pose_from_rotvec([0.02, -0.03, 0.2], [0.03, 0.02, -0.05]) for g in goals]
    )
    X = transform_points(invert(goals), tgt.points)
    uv_star, _ = CAM.project(X)
    batch_ctrl = IBVS(make_features("points", CAM), uv_star, CAM.depth(X))
    batch = run_servo(batch_ctrl, CAM, tgt, starts, desired_pose=goals)
    assert batch.converged.all()
    for b in range(5):
        one_ctrl = IBVS(make_features("points", CAM), uv_star[b], CAM.depth(X[b]))
        one = run_servo(one_ctrl, CAM, tgt, starts[b], desired_pose=goals[b])
        assert one.iterations[0] == batch.iterations[b]
        np.testing.assert_allclose(one.final_poses[0], batch.final_poses[b], atol=1e-12)
