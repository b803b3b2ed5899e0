"""Run a policy on a servo env for many seeded episodes and summarise the outcome."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import vsgym.envs  # noqa: F401  (registers the ids)
from vsgym.parallel import chunks, run_tasks, worker_cache

__all__ = [
    "EpisodeLog",
    "EvaluationResult",
    "evaluate_policy",
    "run_episode",
    "border_margin",
    "EPISODES_PER_TASK",
    "wilson_interval",
]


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
    margin: np.ndarray | None = None  # (T+1,) smallest border margin, ``border_margin``


@dataclass
class EvaluationResult:
    """Success rate, final errors and steps to converge over the episodes."""

    env_id: str
    controller: str
    episodes: list[EpisodeLog] = field(default_factory=list)
    env_kwargs: dict = field(default_factory=dict)
    seed: int = 0
    seconds: float = 0.0
    frames: list[np.ndarray] = field(default_factory=list)  # video frames of one episode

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


def wilson_interval(successes: int, n: int) -> list[float]:
    """95 % Wilson score interval [low, high] of a success rate (``successes`` of ``n``).

    SciPy's (``binomtest(...).proportion_ci(method="wilson")``), as a list for the JSON.
    """
    from scipy.stats import binomtest

    if n <= 0:
        raise ValueError(f"n must be > 0, got {n}")
    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return [float(ci.low), float(ci.high)]


def _nanmean(values) -> float | None:
    arr = np.asarray(values, dtype=float)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else None


EPISODES_PER_TASK = 2
"""Episodes run as one task (``vsgym.parallel``): each worker reuses one env for all its
tasks, so a task costs little more than its episodes and small tasks balance well."""


@dataclass(frozen=True)
class _EpisodeChunk:
    """One task of ``evaluate_policy``: episodes ``first .. first + count - 1`` (picklable)."""

    env_id: str
    env_kwargs: dict
    policy: Any
    seed: int  # the seed of the first episode; episode k is reset with seed + k
    first: int
    count: int
    frames_of: int | None = None
    label: str = ""


def _cached_env(env_id: str, env_kwargs: dict) -> gym.Env:
    """This worker's env of ``env_id`` with ``env_kwargs``, made once (``worker_cache``).

    Reuse is safe: every episode starts with ``reset(seed=...)``, which redraws the
    whole start state, as in the sequential loop that always used one env.
    """
    key = ("vsgym.envs.evaluation", env_id, repr(sorted(env_kwargs.items())))
    return worker_cache(key, lambda: gym.make(env_id, **env_kwargs))


def run_episode(
    env: gym.Env,
    policy,
    seed: int,
    *,
    options: dict | None = None,
    on_frame: Callable[[gym.Env], None] | None = None,
) -> list[dict]:
    """One episode, the suite's one rollout loop: the ``info`` of the reset and of every step.

    The env is reset with ``seed`` (and ``options``), then ``policy.reset(env)`` where the
    policy has one, then stepped with ``policy(obs)`` until terminated or truncated;
    ``on_frame(env)`` runs after the reset and after every step.
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset(env)
    trace = [info]
    if on_frame:
        on_frame(env)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs))
        trace.append(info)
        if on_frame:
            on_frame(env)
        done = term or trunc
    return trace


def border_margin(uv: np.ndarray, lost: Sequence[int], size: Sequence[float]) -> float:
    """The smallest margin of the visible points to the image border, a fraction of its side.

    The smallest of the zoom observation's four margins (``margin_left`` ... ``margin_bottom``
    of ``vsgym.envs.zoom_control``): min over visible points of u / width, 1 - u / width,
    v / height, 1 - v / height. 0 where no point is visible.

    Args:
        uv: (N, 2) pixels of the points (those of ``lost`` are ignored).
        lost: indices of the points not measured (``info["lost_points"]``).
        size: (width, height) of the image, px.
    """
    visible = np.ones(len(uv), dtype=bool)
    visible[list(lost)] = False
    if not visible.any():
        return 0.0
    rel = np.asarray(uv, dtype=float)[visible] / np.asarray(size, dtype=float)
    return float(min(rel.min(), 1.0 - rel.max()))


def _run_episodes(
    env: gym.Env,
    policy,
    seed: int,
    episodes: Sequence[int],
    on_frame: Callable[[gym.Env, int], None] | None = None,
) -> list[EpisodeLog]:
    """Episodes ``k`` of ``episodes`` reset with ``seed + k``, ``on_frame(env, k)`` per frame."""
    logs = []
    for k in episodes:
        frame = (lambda e, k=k: on_frame(e, k)) if on_frame else None
        trace = run_episode(env, policy, seed + k, on_frame=frame)
        info = trace[-1]
        model = env.unwrapped.nominal_model
        cam = env.unwrapped.camera
        size = (cam.width, cam.height)
        logs.append(
            EpisodeLog(
                seed=seed + k,
                success=bool(info["is_success"]),
                end_reason=info["end_reason"],
                steps=len(trace) - 1,
                pose_errors=np.array([[i["pose_error_m"], i["rotation_error_deg"]] for i in trace]),
                uv=np.array([i["uv"] for i in trace]),
                uv_star=model.uv_star,
                focal=np.array([i["focal"] for i in trace]),
                detection_error_px=_nanmean([i.get("detection_error_px", np.nan) for i in trace])
                or float("nan"),
                margin=np.array([border_margin(i["uv"], i["lost_points"], size) for i in trace]),
            )
        )
    return logs


def _episode_chunk(task: _EpisodeChunk) -> tuple[list[EpisodeLog], list[np.ndarray]]:
    """The task's episode logs, and the video frames of episode ``frames_of`` if it has it."""
    env = _cached_env(task.env_id, task.env_kwargs)
    frames: list[np.ndarray] = []
    on_frame = None
    if task.frames_of is not None:
        from vsgym.envs.video import grab_frame

        def on_frame(env, k):
            if k == task.frames_of:
                frames.append(grab_frame(env))

    episodes = range(task.first, task.first + task.count)
    return _run_episodes(env, task.policy, task.seed, episodes, on_frame), frames


def evaluate_policy(
    env_id: str,
    policy,
    episodes: int,
    *,
    seed: int = 0,
    env_kwargs: dict | None = None,
    progress: bool = False,
    on_frame: Callable[[gym.Env, int], None] | None = None,
    frames_of: int | None = None,
    episodes_per_task: int = EPISODES_PER_TASK,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> EvaluationResult:
    """Run ``policy`` (``reset(env)``, ``__call__(obs)``) for ``episodes`` seeded episodes.

    Episode k is reset with seed ``seed + k``, whatever the backend, so the result is the
    same on one worker, on a pool and on Ray.

    Args:
        env_id: a registered env id.
        policy: a picklable policy object (each task gets its own copy).
        episodes: number of episodes.
        seed: the seed of episode 0.
        env_kwargs: arguments of ``gym.make``.
        progress: show a progress bar.
        on_frame: ``on_frame(env, k)`` after every reset and step (e.g. to grab video
            frames); runs the episodes here, in this process, so only with one local worker.
        frames_of: an episode whose video frames (``vsgym.envs.video.grab_frame``) go to
            ``result.frames``, on any backend.
        episodes_per_task: episodes of one task.
        backend: ``"local"`` or ``"ray"`` (``vsgym.parallel.run_tasks``); the result
            does not depend on it, nor on ``workers``.
        workers: local processes, or CPUs of a local Ray.
        address: a running Ray cluster (``"auto"``), with backend ``"ray"``.
    """
    import time

    env_kwargs = dict(env_kwargs or {})
    name = getattr(policy, "name", type(policy).__name__)
    result = EvaluationResult(env_id, name, env_kwargs=env_kwargs, seed=seed)
    t0 = time.perf_counter()
    if on_frame is not None:
        if backend != "local" or workers != 1:
            raise ValueError(
                "on_frame runs in this process: it needs backend 'local' with workers=1, "
                f"got backend {backend!r} with workers={workers}; use frames_of instead"
            )
        env = gym.make(env_id, **env_kwargs)
        try:
            result.episodes = _run_episodes(env, policy, seed, range(episodes), on_frame)
        finally:
            env.close()
        result.seconds = time.perf_counter() - t0
        return result
    if frames_of is not None and not 0 <= frames_of < episodes:
        raise ValueError(f"frames_of must be an episode in [0, {episodes}), got {frames_of}")
    tasks = [
        _EpisodeChunk(
            env_id,
            env_kwargs,
            policy,
            seed,
            part.start,
            len(part),
            frames_of if frames_of in part else None,
            label=f"episodes {part.start}-{part.stop - 1}",
        )  # fmt: skip
        for part in chunks(episodes, episodes_per_task)
    ]
    desc = f"{env_id} {name}"
    parts = run_tasks(
        _episode_chunk,
        tasks,
        backend=backend,
        workers=workers,
        address=address,
        desc=desc,
        progress=progress,
    )
    for logs, frames in parts:
        result.episodes.extend(logs)
        result.frames.extend(frames)
    result.seconds = time.perf_counter() - t0
    return result
