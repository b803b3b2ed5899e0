from types import SimpleNamespace

import numpy as np
import pytest

from vsgym.stats import (
    median_ci,
    paired_against,
    paired_median_difference,
    spread,
    summarize_evaluation,
)


def test_median_ci_is_seeded_and_brackets_the_median():
    x = np.random.default_rng(0).normal(3.0, 1.0, 400)
    lo, hi = median_ci(x, np.random.default_rng(1))
    assert lo < np.median(x) < hi and hi - lo < 0.5
    assert median_ci(x, np.random.default_rng(1)) == [lo, hi]


def test_median_ci_agrees_with_the_textbook_percentile_bootstrap():
    # the hand-written percentile bootstrap it replaced: same method, other draws
    x = np.random.default_rng(2).lognormal(0.0, 0.5, 200)
    boots = np.median(np.random.default_rng(3).choice(x, (20000, x.size)), axis=1)
    ref = np.percentile(boots, [2.5, 97.5])
    got = median_ci(x, np.random.default_rng(4), n_boot=20000)
    assert np.allclose(got, ref, atol=0.05 * (ref[1] - ref[0]))
    # the asymptotic interval of the median, 1.96 sqrt(pi/2) sigma/sqrt(n), sets the width
    width = 2 * 1.96 * np.sqrt(np.pi / 2) * 1.0 / np.sqrt(400)
    y = np.random.default_rng(5).normal(0.0, 1.0, 400)
    lo, hi = median_ci(y, np.random.default_rng(6))
    assert 0.7 * width < hi - lo < 1.3 * width


def test_median_ci_edge_cases_and_bad_input():
    assert median_ci([2.5], np.random.default_rng(0)) == [2.5, 2.5]
    assert median_ci([1.0, 1.0, 1.0], np.random.default_rng(0)) == [1.0, 1.0]
    for bad in ([], [1.0, np.nan], [[1.0, 2.0]]):
        with pytest.raises(ValueError, match="finite sample"):
            median_ci(bad, np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_boot"):
        median_ci([1.0, 2.0], np.random.default_rng(0), n_boot=0)


def test_summarize_evaluation_reads_the_episodes():
    def episode(errors, focal, success):
        return SimpleNamespace(pose_errors=np.array(errors), focal=np.array(focal), success=success)

    episodes = [
        episode([[0.01, 1.0], [0.0005, 0.05], [0.0004, 0.04]], [400, 500, 600], True),
        episode([[0.02, 2.0], [0.01, 1.0]], [400, 450], False),
    ]
    summary = {
        "episodes": 2,
        "success_rate": 0.5,
        "success_rate_ci95": [0.1, 0.9],
        "detection_error_px": 0.2,
        "end_reasons": {"success": 1},
        "seconds": 1.0,
    }
    result = SimpleNamespace(
        controller="c", env_kwargs={}, episodes=episodes, summary=lambda: summary
    )
    row = summarize_evaluation(result, (0.001, 0.1), np.random.default_rng(0))
    assert row["steps_to_tolerance"] == {"median": 1.0, "reached": 1}
    assert row["final_translation_error_mm"]["median"] == np.median([0.4, 10.0])
    assert row["final_focal_px"]["median"] == 525.0 and row["success_rate"] == 0.5
    assert row["successes"] == [True, False]
    assert row["final_translation_errors_mm"] == pytest.approx([0.4, 10.0])
    assert row["final_rotation_errors_deg"] == [0.04, 1.0]


def test_paired_against_refuses_rows_on_other_seeds():
    ref = {"label": "rule", "successes": [True, False]}
    with pytest.raises(ValueError, match="same seeds"):
        paired_against([{"label": "x", "successes": [True]}], ref)


def test_paired_median_difference_has_exact_answers_where_one_exists():
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 50, 40).astype(float)
    # identical errors: every resample's difference is 0
    assert paired_median_difference(ref, ref, rng) == {"estimate": 0.0, "ci95": [0.0, 0.0]}
    # a constant shift on every episode: the paired resamples all differ by it exactly
    assert paired_median_difference(ref + 3.0, ref, rng) == {"estimate": 3.0, "ci95": [3.0, 3.0]}
    # one episode: the difference itself
    assert paired_median_difference([5.0], [2.0], rng)["ci95"] == [3.0, 3.0]
    # seeded, and pairing matters: unpaired noise, the same medians, a wide interval
    a, b = rng.normal(1.0, 1.0, 200), rng.normal(1.0, 1.0, 200)
    got = paired_median_difference(a, b, np.random.default_rng(7))
    assert got == paired_median_difference(a, b, np.random.default_rng(7))
    assert got["ci95"][0] < got["estimate"] < got["ci95"][1]
    for bad in (([1.0, 2.0], [1.0]), ([], []), ([1.0, np.nan], [1.0, 2.0])):
        with pytest.raises(ValueError, match="paired difference"):
            paired_median_difference(*bad, rng)
    with pytest.raises(ValueError, match="n_boot"):
        paired_median_difference([1.0], [1.0], rng, n_boot=0)


def test_paired_against_adds_the_error_bootstrap_with_a_generator():
    ref = {"label": "rule", "successes": [True, True, False],
           "final_translation_errors_mm": [1.0, 2.0, 3.0],
           "final_rotation_errors_deg": [0.1, 0.2, 0.3]}  # fmt: skip
    worse = {**ref, "label": "agent", "final_translation_errors_mm": [2.0, 3.0, 4.0]}
    paired_against([ref, worse], ref, np.random.default_rng(0))
    assert ref["vs_reference"]["final_translation_error_mm_difference"] == {
        "estimate": 0.0,
        "ci95": [0.0, 0.0],
    }
    v = worse["vs_reference"]
    assert v["final_translation_error_mm_difference"] == {"estimate": 1.0, "ci95": [1.0, 1.0]}
    assert v["final_rotation_error_deg_difference"] == {"estimate": 0.0, "ci95": [0.0, 0.0]}
    assert v["mcnemar_p"] == 1.0
    plain = {"label": "x", "successes": [True, True, False]}
    paired_against([plain], ref)  # no generator: success only, as before
    assert set(plain["vs_reference"]) == {"reference", "reference_only", "this_only",
                                          "mcnemar_p"}  # fmt: skip


def test_spread_is_the_population_std():
    assert spread([0.0, 1.0]) == {"mean": 0.5, "std": 0.5, "values": [0.0, 1.0]}
