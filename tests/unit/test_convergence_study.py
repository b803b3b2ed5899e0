import numpy as np
import pytest

from vsgym.cameras import PinholeCamera, UnifiedCamera
from vsgym.controllers.studies.convergence import (
    FAILURE_CAUSES,
    convergence_study,
    random_views,
    tahri_pose_pairs,
)
from vsgym.freecam import run_servo
from vsgym.geometry import invert, pose_from_rotvec, transform_points
from vsgym.targets import get_target

CAM = PinholeCamera(800, 400, 400, 800, 800)


def test_random_views_follow_the_protocol():
    tgt = get_target("square")
    poses = random_views(np.random.default_rng(0), tgt, CAM, 200)
    uv, valid = CAM.project(transform_points(invert(poses), tgt.points))
    assert valid.all() and (uv >= 1).all() and (uv <= 800).all()
    # camera at -t: t_z = 1.7 U[0, 1] moves the target away, never nearer
    assert (poses[:, 2, 3] <= 0).all() and (poses[:, 2, 3] >= -1.7).all()
    # rotations about the optical axis cover the whole circle
    x_axis = poses[:, :3, 0]
    roll = np.arctan2(x_axis[:, 1], x_axis[:, 0])
    assert np.histogram(roll, bins=4, range=(-np.pi, np.pi))[0].min() > 25
    a = tahri_pose_pairs(np.random.default_rng(3), tgt, CAM, 10)
    b = tahri_pose_pairs(np.random.default_rng(3), tgt, CAM, 10)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_study_is_reproducible_and_sdelta_beats_points():
    tgt = get_target("square")
    r1 = convergence_study(tgt, CAM, ["sdelta", "points"], runs=60, seed=4)
    r2 = convergence_study(tgt, CAM, ["sdelta", "points"], runs=60, seed=4)
    assert r1.rates == r2.rates and r1.failures == r2.failures
    assert r1.rates["sdelta"] >= 0.95
    assert r1.rates["points"] < r1.rates["sdelta"]
    for name in ("sdelta", "points"):
        total = round(r1.rates[name] * 60) + sum(r1.failures[name].values())
        assert total == 60 and set(r1.failures[name]) == set(FAILURE_CAUSES)
    doc = r1.to_json()
    assert {"target", "camera", "runs", "seed", "noisy", "rates", "failures", "seconds"} <= set(doc)


def test_batched_study_equals_one_run_at_a_time():
    tgt = get_target("tahri6")
    kw = dict(runs=12, seed=1, max_iter=400)
    batched = convergence_study(tgt, CAM, ["sdelta", "points"], **kw)
    single = convergence_study(tgt, CAM, ["sdelta", "points"], one_by_one=True, **kw)
    assert batched.rates == single.rates and batched.failures == single.failures


def test_noisy_study_and_fisheye_camera():
    tgt = get_target("square")
    noisy = convergence_study(tgt, CAM, ["sdelta"], runs=20, seed=2, noisy=True)
    assert noisy.noisy and noisy.settings["focal_error"] == 0.1
    assert noisy.settings["pp_error_px"] == 20.0 and noisy.settings["pixel_noise_px"] == 0.1
    assert noisy.rates["sdelta"] >= 0.9
    fisheye = UnifiedCamera(722.9, 400, 400, 800, 800, 1.71)
    res = convergence_study(tgt, fisheye, ["sdelta", "points"], runs=20, seed=2)
    assert res.rates["sdelta"] >= 0.9
    assert res.settings["max_tilt_deg"] > 40  # the wider image allows wider views


def test_a_stall_under_noise_is_a_local_minimum():
    """A controller that jitters without progress, far from the goal, is stopped as stalled."""

    class Jitter:
        def __init__(self):
            self.rng = np.random.default_rng(0)

        def twist(self, uv, true_depth=None, runs=None):
            v = self.rng.normal(0, 1e-4, size=uv.shape[:-2] + (6,))
            return v, np.ones(uv.shape[:-2] + (8,))

    tgt = get_target("square")
    start = pose_from_rotvec([0, 0, 0.5], [0.2, 0, 0])
    res = run_servo(Jitter(), CAM, tgt, start, max_iter=1000, stall_window=100)
    assert res.status[0] == "local_minimum" and res.iterations[0] == 100


def test_bad_arguments():
    tgt = get_target("square")
    with pytest.raises(ValueError, match="unknown feature set 'lines'"):
        convergence_study(tgt, CAM, ["lines"], runs=2)
    with pytest.raises(ValueError, match="runs must be > 0"):
        convergence_study(tgt, CAM, ["points"], runs=0)
