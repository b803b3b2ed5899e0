"""Worst per-point depth errors: the smallest relative error that makes Q unstable."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import minimize

from vsgym._checks import float_array, positive_int
from vsgym._types import FloatArray, Pixels
from vsgym.cameras import Camera
from vsgym.controllers.ibvs import FeatureSet
from vsgym.controllers.robustness.closed_loop import (
    closed_loop_matrix,
    stability_margin,
    true_interaction,
)

__all__ = ["worst_depth_direction", "critical_depth_error", "critical_depth_errors_along"]


def worst_depth_direction(
    features: FeatureSet,
    camera: Camera,
    uv: Pixels,
    depth: FloatArray,
    eps: float,
    *,
    sign_only: bool = False,
    min_imbalance: float = 0.0,
) -> tuple[float, FloatArray]:
    """The smallest stability margin of Q over relative depth errors |delta_i| <= eps.

    Every vertex of the box (2^N, or 4096 seeded ones for N > 12) is evaluated, then
    L-BFGS-B refines from the three best unless they are local minima on the box already,
    or (``sign_only``) a vertex is unstable already. Returns (margin, delta / eps).

    ``min_imbalance`` > 0 keeps only the vertices s with |sum_i Z_i s_i| / sum_i Z_i >=
    ``min_imbalance`` (Z the goal depths ``depth``), and no refinement: directions along
    which the mean depth, a constant-depth controller's single Z, is off by at least that
    fraction of eps (the worst vertex is often nearly balanced, and blind to it).

    Raises:
        ValueError: ``min_imbalance`` outside [0, 1], or no vertex that balanced.
    """
    depth = float_array("depth", depth, (-1,))
    n = len(depth)
    if not 0.0 <= min_imbalance <= 1.0:
        raise ValueError(f"min_imbalance must be in [0, 1], got {min_imbalance!r}")
    L = true_interaction(features, camera, uv, depth)  # the truth does not move

    def margins(delta: FloatArray) -> FloatArray:
        z = depth * (1 + delta)
        L_hat = features.interaction(np.broadcast_to(uv, z.shape + (2,)), z)
        return stability_margin(np.linalg.pinv(L_hat) @ L)

    if n <= 12:
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
    else:
        signs = np.random.default_rng(0).choice((-1.0, 1.0), size=(4096, n))
    if min_imbalance > 0:
        signs = signs[np.abs(signs @ depth) >= min_imbalance * depth.sum() - 1e-12]
        if not len(signs):
            raise ValueError(f"no sign vertex has a depth imbalance >= {min_imbalance}")
    at_vertices = margins(eps * signs)
    best_m, best_d = float(at_vertices.min()), eps * signs[int(np.argmin(at_vertices))]
    if (sign_only and best_m <= 0) or min_imbalance > 0:
        return best_m, best_d / eps

    def fun(d: FloatArray) -> tuple[float, FloatArray]:
        # value and central-difference gradient in one batch
        h = 1e-7
        m = margins(np.concatenate([d[None], d + h * np.eye(n), d - h * np.eye(n)]))
        return float(m[0]), (m[1 : n + 1] - m[n + 1 :]) / (2 * h)

    for i in np.argsort(at_vertices)[:3]:
        _, grad = fun(eps * signs[i])
        if np.all(grad * signs[i] <= 0):
            continue  # a local minimum of the box already: every inward move raises the margin
        res = minimize(
            fun,
            eps * signs[i],
            jac=True,
            method="L-BFGS-B",
            bounds=[(-eps, eps)] * n,
            options={"maxiter": 30},
        )
        if res.fun < best_m:
            best_m, best_d = float(res.fun), res.x
    return best_m, best_d / eps


def critical_depth_error(
    features: FeatureSet,
    camera: Camera,
    uv: Pixels,
    depth: FloatArray,
    *,
    upper: float = 0.99,
    tol: float = 1e-5,
    min_imbalance: float = 0.0,
) -> tuple[float, FloatArray]:
    """Smallest eps such that some per-point relative depth errors |delta_i| <= eps make Q unstable.

    Bisection on eps of ``worst_depth_direction`` (worst case over the directions, or
    over the vertices of at least ``min_imbalance``, see there). Returns (eps, d) with d
    the worst direction (max |d_i| = 1); eps = inf when Q stays stable up to ``upper``.
    """
    depth = float_array("depth", depth, (-1,))
    if stability_margin(closed_loop_matrix(features, camera, uv, depth, depth)) <= 0:
        raise ValueError("Q is not stable even without depth error (rank-deficient features?)")
    kw = {"sign_only": True, "min_imbalance": min_imbalance}
    m_up, d_up = worst_depth_direction(features, camera, uv, depth, upper, **kw)
    if m_up > 0:
        return float("inf"), d_up
    lo, hi, d_hi = 0.0, upper, d_up
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        m, d = worst_depth_direction(features, camera, uv, depth, mid, **kw)
        if m > 0:
            lo = mid
        else:
            hi, d_hi = mid, d
    return hi, d_hi


def critical_depth_errors_along(
    features: FeatureSet,
    camera: Camera,
    uv: Pixels,
    depth: FloatArray,
    directions: FloatArray,
    *,
    upper: float = 0.5,
    steps: int = 500,
) -> FloatArray:
    """First relative error e making Q unstable along each direction (K, N), Z_i (1 + e d_i).

    Scanned on ``steps`` values in (0, upper], the first crossing refined by bisection;
    inf where Q stays stable up to ``upper``. Directions are used as given (scale them,
    e.g. max |d_i| = 1, to read e as the largest per-point error).
    """
    depth = float_array("depth", depth, (-1,))
    d = float_array("directions", directions, (depth.shape[-1],)).reshape(-1, len(depth))
    L = true_interaction(features, camera, uv, depth)

    def margins(e: FloatArray) -> FloatArray:  # e (..., K) -> (..., K)
        z = depth * (1 + e[..., None] * d)
        L_hat = features.interaction(np.broadcast_to(uv, z.shape + (2,)), z)
        return stability_margin(np.linalg.pinv(L_hat) @ L)

    grid = np.linspace(0, upper, positive_int("steps", steps) + 1)[1:]
    unstable = margins(np.broadcast_to(grid[:, None], (len(grid), len(d)))) <= 0
    found = unstable.any(axis=0)
    first = np.argmax(unstable, axis=0)
    hi = grid[first]
    lo = np.where(first > 0, grid[np.maximum(first - 1, 0)], 0.0)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        bad = margins(mid) <= 0
        hi, lo = np.where(bad, mid, hi), np.where(bad, lo, mid)
    return np.where(found, hi, np.inf)
