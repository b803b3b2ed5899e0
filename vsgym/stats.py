"""Statistics of evaluations shared by the studies: bootstrap intervals, a study's row.

Numpy and SciPy; randomness only through the caller's ``numpy.random.Generator``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["median_ci", "paired_against", "summarize_evaluation"]


def median_ci(values: Any, rng: np.random.Generator, n_boot: int = 2000) -> list[float]:
    """95 % percentile-bootstrap interval of the median of ``values``.

    ``scipy.stats.bootstrap`` (``method="percentile"``) with ``n_boot`` resamples drawn
    from ``rng``: the same generator state gives the same interval. A single value has
    the degenerate interval [value, value] (SciPy needs two).

    Args:
        values: the sample (1-D, finite).
        rng: the generator of the resampling.
        n_boot: bootstrap resamples (>= 1).

    Raises:
        ValueError: if ``values`` is empty, not 1-D or not finite, or ``n_boot`` < 1.
    """
    from scipy.stats import bootstrap

    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(
            f"median_ci needs a non-empty 1-D finite sample, got shape {values.shape}"
        )
    if isinstance(n_boot, bool) or not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    if values.size == 1:
        return [float(values[0])] * 2
    res = bootstrap(
        (values,), np.median, n_resamples=n_boot, method="percentile", rng=rng, vectorized=True
    )
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def summarize_evaluation(
    result: Any, tolerance: tuple[float, float], rng: np.random.Generator
) -> dict[str, Any]:
    """A study's row for one evaluation (an ``EvaluationResult`` of ``vsgym.envs``).

    Success rate and its Wilson interval, median final translation (mm) and rotation
    (deg) errors with bootstrap intervals, detection error, median final focal, and the
    steps until both errors are within ``tolerance`` (m, deg), and the per-episode
    ``successes`` (in seed order, for paired tests such as :func:`paired_against`).
    """
    summary = result.summary()
    final = np.array([e.pose_errors[-1] for e in result.episodes])
    reach = []
    for e in result.episodes:
        within = (e.pose_errors[:, 0] < tolerance[0]) & (e.pose_errors[:, 1] < tolerance[1])
        reach.append(int(np.argmax(within)) if within.any() else None)
    reached = [r for r in reach if r is not None]
    return {
        "controller": result.controller,
        "env_kwargs": result.env_kwargs,
        "episodes": summary["episodes"],
        "success_rate": summary["success_rate"],
        "success_rate_ci95": summary["success_rate_ci95"],
        "final_translation_error_mm": {
            "median": float(np.median(final[:, 0]) * 1e3),
            "ci95": [1e3 * v for v in median_ci(final[:, 0], rng)],
        },
        "final_rotation_error_deg": {
            "median": float(np.median(final[:, 1])),
            "ci95": median_ci(final[:, 1], rng),
        },
        "detection_error_px": summary["detection_error_px"],
        "final_focal_px": {"median": float(np.median([e.focal[-1] for e in result.episodes]))},
        "steps_to_tolerance": {
            "median": float(np.median(reached)) if reached else None,
            "reached": len(reached),
        },
        "end_reasons": summary["end_reasons"],
        "seconds": summary["seconds"],
        "successes": [bool(e.success) for e in result.episodes],  # per seed, for pairing
    }


def paired_against(rows: list[dict[str, Any]], reference: dict[str, Any]) -> None:
    """Add to each row its paired comparison with ``reference`` on the same seeds.

    ``vs_reference`` holds the episodes only the reference won, only this row won, and
    the exact McNemar p-value (a two-sided binomial test on the discordant pairs).

    Args:
        rows: study rows with a per-seed ``successes`` list (updated in place).
        reference: the row compared against, with ``label`` and ``successes``.

    Raises:
        ValueError: if a row's seeds do not pair with the reference's (lengths differ).
    """
    from scipy.stats import binomtest

    ref = np.asarray(reference["successes"], dtype=bool)
    for row in rows:
        this = np.asarray(row["successes"], dtype=bool)
        if this.shape != ref.shape:
            raise ValueError(
                f"paired rows need the same seeds: {row.get('label')!r} has {this.size} "
                f"episodes, the reference {reference.get('label')!r} {ref.size}"
            )
        b, c = int(np.sum(ref & ~this)), int(np.sum(this & ~ref))
        p = binomtest(min(b, c), b + c, 0.5).pvalue if b + c else 1.0
        row["vs_reference"] = {
            "reference": reference["label"],
            "reference_only": b,
            "this_only": c,
            "mcnemar_p": float(p),
        }
