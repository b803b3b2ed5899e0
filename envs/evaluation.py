"""Run a policy on a servo env for many seeded episodes and summarise the outcome."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401  (registers the ids)

__all__ = ["EpisodeLog", "EvaluationResult", "evaluate_policy", "wilson_interval"]


@dataclass
class EpisodeLog:
    """One episode: outcome and per-step traces."""

    seed: int
    success: bool
    end_reason: str | None
    steps: int
    pose_errors: np.ndarray  # (T+1, 2): metres, degrees
    uv: np.ndarray  # (T+1, N, 2) pixels
    uv_star: np.ndarray  # (N, 2)
    focal: np.ndarray  # (T+1,)
    detection_error_px: float = float("nan")  # mean over steps, where the env reports it


@dataclass
class EvaluationResult:
    """Success rate, final errors and steps to converge over the episodes."""

    env_id: str
    controller: str
    episodes: list[EpisodeLog] = field(default_factory=list)
    env_kwargs: dict = field(default_factory=dict)
    seed: int = 0
    seconds: float = 0.0

    @property
    def success_rate(self) -> float:
        """Fraction of successful episodes."""
        return float(np.mean([e.success for e in self.episodes]))

    def summary(self) -> dict:
        """The JSON document of the evaluation."""
        final = np.array([e.pose_errors[-1] for e in self.episodes])
        steps = np.array([e.steps for e in self.episodes if e.success])
        reasons: dict[str, int] = {}
        for e in self.episodes:
            key = e.end_reason or "time_limit"
            reasons[key] = reasons.get(key, 0) + 1
        return {
            "env": self.env_id,
            "controller": self.controller,
            "episodes": len(self.episodes),
            "seed": self.seed,
            "env_kwargs": self.env_kwargs,
            "success_rate": self.success_rate,
            "end_reasons": reasons,
            "final_translation_error_m": {
                "median": float(np.median(final[:, 0])),
                "max": float(final[:, 0].max()),
            },
            "final_rotation_error_deg": {
                "median": float(np.median(final[:, 1])),
                "max": float(final[:, 1].max()),
            },
            "success_rate_ci95": wilson_interval(
                sum(e.success for e in self.episodes), len(self.episodes)
            ),
            "detection_error_px": _nanmean([e.detection_error_px for e in self.episodes]),
            "steps_to_converge": {
                "median": float(np.median(steps)) if len(steps) else None,
                "max": int(steps.max()) if len(steps) else None,
            },
            "seconds": self.seconds,
        }


def wilson_interval(successes: int, n: int, z: float = 1.96) -> list[float]:
    """95 % Wilson score interval [low, high] of a success rate (``successes`` of ``n``)."""
    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [float(max(centre - half, 0.0)), float(min(centre + half, 1.0))]


def _nanmean(values) -> float | None:
    arr = np.asarray(values, dtype=float)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else None


def evaluate_policy(
    env_id: str,
    policy,
    episodes: int,
    *,
    seed: int = 0,
    env_kwargs: dict | None = None,
    progress: bool = False,
    on_frame: Callable[[gym.Env, int], None] | None = None,
) -> EvaluationResult:
    """Run ``policy`` (``reset(env)``, ``__call__(obs)``) for ``episodes`` seeded episodes.

    Episode k is reset with seed ``seed + k``. ``on_frame(env, k)`` is called after every
    reset and step (e.g. to grab video frames).
    """
    import time

    env_kwargs = dict(env_kwargs or {})
    env = gym.make(env_id, **env_kwargs)
    name = getattr(policy, "name", type(policy).__name__)
    result = EvaluationResult(env_id, name, env_kwargs=env_kwargs, seed=seed)
    t0 = time.perf_counter()
    iterator = range(episodes)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"{env_id} {name}", unit="episode")
    try:
        for k in iterator:
            obs, info = env.reset(seed=seed + k)
            policy.reset(env)
            model = env.unwrapped.nominal_model
            trace = [info]
            if on_frame:
                on_frame(env, k)
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(policy(obs))
                trace.append(info)
                if on_frame:
                    on_frame(env, k)
                done = term or trunc
            result.episodes.append(
                EpisodeLog(
                    seed=seed + k,
                    success=bool(info["is_success"]),
                    end_reason=info["end_reason"],
                    steps=len(trace) - 1,
                    pose_errors=np.array(
                        [[i["pose_error_m"], i["rotation_error_deg"]] for i in trace]
                    ),
                    uv=np.array([i["uv"] for i in trace]),
                    uv_star=model.uv_star,
                    focal=np.array([i["focal"] for i in trace]),
                    detection_error_px=_nanmean(
                        [i.get("detection_error_px", np.nan) for i in trace]
                    )
                    or float("nan"),
                )
            )
    finally:
        env.close()
    result.seconds = time.perf_counter() - t0
    return result
