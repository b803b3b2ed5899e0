"""Statistics of evaluations shared by the studies: bootstrap intervals, a study's row.

Numpy and SciPy; randomness only through the caller's ``numpy.random.Generator``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "median_ci",
    "paired_against",
    "paired_median_difference",
    "summarize_evaluation",
    "spread",
]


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
        raise ValueError(f"median_ci needs a non-empty 1-D finite sample, got shape {values.shape}")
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
    ``successes`` and final errors ``final_translation_errors_mm`` and
    ``final_rotation_errors_deg`` (in seed order, for the paired tests of
    :func:`paired_against`).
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
        "final_translation_errors_mm": [float(1e3 * v) for v in final[:, 0]],
        "final_rotation_errors_deg": [float(v) for v in final[:, 1]],
    }


def paired_median_difference(
    this: Any, reference: Any, rng: np.random.Generator, n_boot: int = 2000
) -> dict[str, Any]:
    """The difference of medians ``median(this) - median(reference)`` and its paired interval.

    A paired percentile bootstrap: each of the ``n_boot`` resamples draws episode indices
    with replacement from ``rng`` and takes the *same* indices in both samples (episode k
    of both ran on the same seed), so the interval keeps the pairing; the 2.5 and 97.5
    percentiles of the resampled differences are the 95 % interval. Identical samples
    give [0, 0].

    Args:
        this: per-episode values (1-D, finite), in seed order.
        reference: the reference's values on the same seeds, in the same order.
        rng: the generator of the resampling (the same state gives the same interval).
        n_boot: bootstrap resamples (>= 1).

    Returns:
        ``{"estimate": float, "ci95": [low, high]}``.

    Raises:
        ValueError: samples of other shapes or lengths, not finite, or ``n_boot`` < 1.
    """
    a, b = np.asarray(this, dtype=float), np.asarray(reference, dtype=float)
    if a.ndim != 1 or a.size == 0 or a.shape != b.shape:
        raise ValueError(
            f"a paired difference needs two 1-D samples of one length, got {a.shape} and {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("a paired difference needs finite samples")
    if isinstance(n_boot, bool) or not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    idx = rng.integers(0, a.size, size=(n_boot, a.size))
    diffs = np.median(a[idx], axis=1) - np.median(b[idx], axis=1)
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    return {"estimate": float(np.median(a) - np.median(b)), "ci95": [float(lo), float(hi)]}


def spread(values: Any) -> dict[str, Any]:
    """Mean, population standard deviation (``ddof=0``) and the values of a small sample."""
    values = [float(v) for v in values]
    return {"mean": float(np.mean(values)), "std": float(np.std(values)), "values": values}


ERROR_DIFFERENCES = {
    "final_translation_error_mm_difference": "final_translation_errors_mm",
    "final_rotation_error_deg_difference": "final_rotation_errors_deg",
}
"""The keys of ``vs_reference`` that :func:`paired_against` adds with a generator, and the
per-episode row entries each is computed from."""


def paired_against(
    rows: list[dict[str, Any]],
    reference: dict[str, Any],
    rng: np.random.Generator | None = None,
    n_boot: int = 2000,
) -> None:
    """Add to each row its paired comparison with ``reference`` on the same seeds.

    ``vs_reference`` holds the episodes only the reference won, only this row won, and
    the exact McNemar p-value (a two-sided binomial test on the discordant pairs). With
    ``rng``, also the paired bootstrap of the median final errors
    (:func:`paired_median_difference`, this row minus the reference, the same resampled
    episodes for both): ``final_translation_error_mm_difference`` and
    ``final_rotation_error_deg_difference``, each ``{"estimate", "ci95"}``.

    Args:
        rows: study rows with a per-seed ``successes`` list (updated in place), and with
            ``rng`` the per-seed ``final_translation_errors_mm`` and
            ``final_rotation_errors_deg`` of :func:`summarize_evaluation`.
        reference: the row compared against, with ``label`` and ``successes`` (and the
            per-seed errors with ``rng``).
        rng: the generator of the error bootstrap (None: success only).
        n_boot: bootstrap resamples of each error difference.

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
        if rng is not None:
            for key, values in ERROR_DIFFERENCES.items():
                row["vs_reference"][key] = paired_median_difference(
                    row[values], reference[values], rng, n_boot
                )
