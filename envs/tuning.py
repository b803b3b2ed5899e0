"""Tune a zoom rule's parameters on training seeds, with the learner's episode budget.

A learned zoom agent counts only against rules tuned as hard as it was trained. The
search is a seeded random search over each rule's declared ranges (candidate 0 is the
rule's defaults, so tuning never does worse than them on the training seeds); every
candidate runs the same training episodes (seeds below ``vsgym.training.train.EVAL_SEED``,
on the fast detection path, as the agent trains), and the best is the one with the
highest success rate, ties broken by the median final translation error. The budget is
candidates x episodes, to be set near the agent's training episodes (the shipped agent:
100,000 steps of 200-step episodes, 500 episodes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from vsgym.parallel import run_tasks

__all__ = ["SEARCH_SPACES", "TuneTask", "tune_rule", "sample_params"]

ZOOM_ID = "vsgym/ZoomControl-v0"

# name -> parameter -> (low, high, "lin" | "log"); constraints are applied in sample_params
SEARCH_SPACES: dict[str, dict[str, tuple[float, float, str]]] = {
    "margin-zoom": {
        "out_margin": (0.02, 0.15, "lin"),
        "in_margin_above_out": (0.02, 0.2, "lin"),
        "gain": (1.0, 30.0, "log"),
    },
    "heuristic-zoom": {
        "band_low": (0.2, 0.8, "lin"),
        "band_width": (0.0, 0.2, "lin"),
        "margin": (0.02, 0.1, "lin"),
        "zoom_in_margin_above": (0.0, 0.2, "lin"),
        "gain": (0.3, 10.0, "log"),
    },
    "zoom-to": {"focal": (500.0, 2000.0, "lin")},
    "tordoff-murray": {
        "alpha": (1e-4, 0.2, "log"),
        "process_noise": (0.05, 5.0, "log"),
        "pixel_noise": (0.1, 3.0, "log"),
        "slow_time": (0.3, 3.0, "lin"),
        "zoom_in_gain": (0.3, 5.0, "log"),
    },
}
"""The ranges each rule's parameters are searched in."""


def _policy_kwargs(name: str, raw: dict[str, float]) -> dict[str, Any]:
    """A rule's constructor arguments from a point of its search space."""
    if name == "margin-zoom":
        out = raw["out_margin"]
        return {
            "out_margin": out,
            "in_margin": out + raw["in_margin_above_out"],
            "gain": raw["gain"],
        }
    if name == "heuristic-zoom":
        lo = raw["band_low"]
        margin = raw["margin"]
        return {
            "size_band": (lo, min(lo + raw["band_width"], 1.0)),
            "margin": margin,
            "zoom_in_margin": min(margin + raw["zoom_in_margin_above"], 0.45),
            "gain": raw["gain"],
        }
    return dict(raw)


def sample_params(name: str, rng: np.random.Generator) -> dict[str, Any]:
    """One random point of ``name``'s search space, as the rule's arguments."""
    if name not in SEARCH_SPACES:
        raise ValueError(f"no search space for {name!r}; tunable: {', '.join(SEARCH_SPACES)}")
    raw = {}
    for key, (lo, hi, scale) in SEARCH_SPACES[name].items():
        if scale == "log":
            raw[key] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        else:
            raw[key] = float(rng.uniform(lo, hi))
    return _policy_kwargs(name, raw)


@dataclass(frozen=True)
class TuneTask:
    """One candidate of a rule, run on the training episodes (picklable)."""

    name: str
    index: int
    params: dict
    episodes: int
    seed: int  # the first training episode's seed
    env_kwargs: dict
    env_id: str = ZOOM_ID


def evaluate_candidate(task: TuneTask) -> dict[str, Any]:
    """The candidate's success rate and median final errors on its episodes."""
    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.envs.policies import make_policy

    policy = make_policy(task.name, task.env_id, policy_kwargs=task.params)
    result = evaluate_policy(
        task.env_id, policy, task.episodes, seed=task.seed, env_kwargs=task.env_kwargs
    )
    final = np.array([e.pose_errors[-1] for e in result.episodes])
    return {
        "index": task.index,
        "params": task.params,
        "success_rate": result.success_rate,
        "median_translation_error_mm": float(np.median(final[:, 0]) * 1e3),
        "median_rotation_error_deg": float(np.median(final[:, 1])),
    }


def tune_rule(
    name: str,
    *,
    candidates: int = 25,
    episodes: int = 20,
    seed: int = 0,
    env_kwargs: dict | None = None,
    runner: Callable[[Callable, list], list] = run_tasks,
    env_id: str = ZOOM_ID,
) -> dict[str, Any]:
    """Random search of ``name``'s parameters on the training episodes.

    Args:
        name: a rule of ``SEARCH_SPACES``.
        candidates: parameter sets tried (the first is the rule's defaults).
        episodes: training episodes per candidate (seeds ``seed .. seed + episodes - 1``).
        seed: the first episode's seed (training seeds: below 10000) and the search's.
        env_kwargs: the env's arguments (default: the fast detection path, as the agent).
        runner: ``runner(evaluate_candidate, tasks)`` -> results in order.
        env_id: the zoom env it is tuned on (``vsgym.envs.ZOOM_ENV_IDS``).

    Returns:
        The best parameters, every candidate's scores and the budget in episodes.
    """
    if name not in SEARCH_SPACES:
        raise ValueError(f"no search space for {name!r}; tunable: {', '.join(SEARCH_SPACES)}")
    if candidates < 1 or episodes < 1:
        raise ValueError(f"candidates and episodes must be >= 1, got {candidates}, {episodes}")
    if not 0 <= seed or seed + episodes > 10_000:
        raise ValueError(f"training episodes must have seeds in [0, 10000), got {seed}+{episodes}")
    env_kwargs = {"detection": "fast", **(env_kwargs or {})}
    rng = np.random.default_rng([seed, sorted(SEARCH_SPACES).index(name)])
    params = [{}] + [sample_params(name, rng) for _ in range(candidates - 1)]
    tasks = [TuneTask(name, i, p, episodes, seed, env_kwargs, env_id) for i, p in enumerate(params)]
    results = runner(evaluate_candidate, tasks)
    best = max(results, key=lambda r: (r["success_rate"], -r["median_translation_error_mm"]))
    return {
        "rule": name,
        "params": best["params"],
        "best": best,
        "candidates": results,
        "budget_episodes": candidates * episodes,
        "episodes_per_candidate": episodes,
        "seeds": [seed, seed + episodes - 1],
        "env_id": env_id,
        "env_kwargs": env_kwargs,
    }
