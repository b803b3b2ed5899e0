"""Batched free-camera servoing vs the same runs one at a time, as a ratio in one process,
and the control law's pseudo-inverse (normal equations, ``pseudo_inverse_apply``) against
``np.linalg.pinv`` (an SVD per run) on the runs' interaction matrices.

python benchmarks/bench_freecam.py [--runs 200] [--repeats 3]
"""

import argparse
import time

import numpy as np

from vsgym.cameras import PinholeCamera
from vsgym.controllers import IBVS, make_features
from vsgym.freecam import random_start_poses, run_servo
from vsgym.geometry import invert, transform_points
from vsgym.targets import get_target


def best_of(repeats, fn):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def workload(runs):
    """The benchmark's IBVS (points, ``tahri6``), camera, target and ``runs`` start poses.

    Uses only what every revision has, for ``time_table1.py`` under ``bench_against.py``.
    """
    cam = PinholeCamera(800, 400, 400, 800, 800)
    tgt = get_target("tahri6")
    X = transform_points(invert(tgt.desired_pose), tgt.points)
    uv_star, _ = cam.project(X)
    ctrl = IBVS(make_features("points", cam), uv_star, cam.depth(X), gain=0.1)
    return ctrl, cam, tgt, random_start_poses(np.random.default_rng(0), tgt, cam, runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    ctrl, cam, tgt, starts = workload(args.runs)

    def batched():
        return run_servo(ctrl, cam, tgt, starts, max_iter=300, record=False)

    def one_by_one():
        return [run_servo(ctrl, cam, tgt, s, max_iter=300, record=False) for s in starts]

    res = batched()
    iters = int(res.iterations.sum())
    t_batch = best_of(args.repeats, batched)
    t_loop = best_of(args.repeats, one_by_one)
    print(f"{args.runs} runs of IBVS on tahri6, {iters} control iterations in all")
    print(
        f"  batched:    {t_batch:.3f} s  ({iters / t_batch:,.0f} iterations/s, "
        f"{1e6 * t_batch / iters:.1f} us per run-iteration)"
    )
    print(
        f"  one by one: {t_loop:.3f} s  ({iters / t_loop:,.0f} iterations/s, "
        f"{1e6 * t_loop / iters:.1f} us per run-iteration)"
    )
    print(f"  speed-up of batching: {t_loop / t_batch:.1f}x")

    from vsgym.controllers.ibvs import PINV_THRESHOLD, pseudo_inverse_apply

    X0 = transform_points(invert(starts), tgt.points)
    uv0, _ = cam.project(X0)
    s, L = ctrl.features.value_and_interaction(uv0, cam.depth(X0))
    e = ctrl.features.error(s, ctrl.s_star)
    reps = 20 * args.repeats

    def fast():
        return pseudo_inverse_apply(L, e)

    def svd():
        return (np.linalg.pinv(L, rcond=PINV_THRESHOLD) @ e[..., None])[..., 0]

    t_fast = best_of(reps, fast)
    t_svd = best_of(reps, svd)
    print(f"L^+ e of {args.runs} interaction matrices {L.shape[1:]} (best of {reps}):")
    print(f"  normal equations: {1e6 * t_fast:7.0f} us   np.linalg.pinv: {1e6 * t_svd:7.0f} us")
    print(f"  ratio: {t_svd / t_fast:.1f}x, largest difference {np.abs(fast() - svd()).max():.1e}")


if __name__ == "__main__":
    main()
