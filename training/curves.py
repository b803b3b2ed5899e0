"""Learning curves of ``vsgym train`` runs: held-out success rate and return against steps.

A run folder's ``evaluations.json`` (``vsgym.training.train``) lists its evaluations on
the held-out seeds: steps, success rate, mean return. ``read_run`` reads one run;
runs of the same env and algorithm (seeds, or a sweep's runs) form one curve, their mean
with a band of one standard deviation over the runs (``mean_band``), drawn by
``plot_learning_curves``; ``vsgym plot`` is the command. Reads JSON and YAML only: no
torch, SB3 or PyBullet.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "RunCurve",
    "METRICS",
    "find_runs",
    "read_run",
    "group_runs",
    "mean_band",
    "plot_learning_curves",
]

METRICS: tuple[str, ...] = ("success_rate", "mean_reward")
"""The evaluation values a curve has, in the order of the figure's panels."""


@dataclass(frozen=True)
class RunCurve:
    """The evaluations of one run.

    Attributes:
        run_dir: the run folder.
        env_id: its env id.
        algo: its algorithm (lower case).
        seed: its training seed (None where the run folder does not say).
        timesteps: the steps of its evaluations, increasing, shape (E,).
        success_rate: held-out success rate at each evaluation, in [0, 1], shape (E,).
        mean_reward: mean held-out return at each evaluation, shape (E,).
    """

    run_dir: Path
    env_id: str
    algo: str
    seed: int | None
    timesteps: np.ndarray
    success_rate: np.ndarray
    mean_reward: np.ndarray

    @property
    def key(self) -> tuple[str, str]:
        """(env id, algorithm): the runs of one curve."""
        return self.env_id, self.algo


def find_runs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """The run folders of ``paths``: each a run folder or a folder holding run folders.

    A folder with ``evaluations.json`` is a run; any other folder stands for every run
    below it (a ``--log-folder``, an ``<algo>`` folder, a sweep), in name order, less the
    runs a sweep set aside (``<run>.failed``, ``<run>.failed-<k>``) and hidden folders.

    Raises:
        ValueError: a path that does not exist, or a folder without any run.
    """
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.is_dir():
            raise ValueError(f"run folder {str(path)!r} does not exist (or is not a folder)")
        if (path / "evaluations.json").is_file():
            runs = [path]
        else:
            runs = sorted(
                p.parent
                for p in path.rglob("evaluations.json")
                if not any(
                    ".failed" in part or part.startswith(".")
                    for part in p.parent.relative_to(path).parts
                )
            )
        if not runs:
            raise ValueError(
                f"{str(path)!r} holds no run: a vsgym train run folder has evaluations.json"
            )
        found.extend(r for r in runs if r not in found)
    return found


def read_run(run_dir: str | os.PathLike) -> RunCurve:
    """The evaluations of a run folder (``evaluations.json``; env, algo, seed from its records).

    Raises:
        ValueError: no ``evaluations.json``, one that is not the train command's (not
            JSON, no list of evaluations with ``timesteps``, ``success_rate`` and
            ``mean_reward``), no evaluation yet, or an unknown env or algorithm.
    """
    run_dir = Path(run_dir)
    path = run_dir / "evaluations.json"
    if not path.is_file():
        raise ValueError(f"{str(run_dir)!r} is not a run folder: no evaluations.json")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        rows = data["evaluations"]
        table = {
            key: np.array([float(r[key]) for r in rows], dtype=float)
            for key in ("timesteps",) + METRICS
        }
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{path}: not a vsgym train evaluations file ({type(exc).__name__}: {exc})"
        ) from None
    if not rows:
        raise ValueError(f"{path}: no evaluation yet (the first comes after --eval-freq steps)")
    args = _args(run_dir)
    env_id = data.get("env_id") or args.get("env")
    algo = data.get("algo") or args.get("algo")
    if not isinstance(env_id, str) or not isinstance(algo, str):
        raise ValueError(
            f"{str(run_dir)!r}: its env and algorithm are unknown (neither evaluations.json "
            "nor args.yml names them)"
        )
    order = np.argsort(table["timesteps"], kind="stable")
    seed = args.get("seed")
    return RunCurve(
        run_dir,
        env_id,
        algo.lower(),
        int(seed) if isinstance(seed, int) else (0 if "seed" in args else None),
        table["timesteps"][order],
        table["success_rate"][order],
        table["mean_reward"][order],
    )


def _args(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "args.yml"
    if not path.is_file():
        return {}
    import yaml

    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return data if isinstance(data, dict) else {}


def group_runs(curves: Sequence[RunCurve]) -> dict[tuple[str, str], list[RunCurve]]:
    """The runs by (env id, algorithm), in order of first appearance."""
    groups: dict[tuple[str, str], list[RunCurve]] = {}
    for curve in curves:
        groups.setdefault(curve.key, []).append(curve)
    return groups


def mean_band(
    curves: Sequence[RunCurve], metric: str = "success_rate"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and standard deviation of ``metric`` over runs, at the steps they share.

    Runs evaluated at the same steps (one ``--eval-freq``) are averaged there; otherwise
    each run is interpolated linearly onto the union of the steps within the range every
    run covers.

    Args:
        curves: runs (of one env and algorithm).
        metric: a name of ``METRICS``.

    Returns:
        (steps, mean, std) over the runs (std 0 for one run), each of shape (S,).

    Raises:
        ValueError: no runs, an unknown metric, or runs whose step ranges do not overlap.
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    if not curves:
        raise ValueError("mean_band needs at least one run")
    start = max(float(c.timesteps[0]) for c in curves)
    stop = min(float(c.timesteps[-1]) for c in curves)
    if start > stop:
        raise ValueError(
            "the runs' evaluations cover no common steps: "
            + ", ".join(f"{c.run_dir} {c.timesteps[0]:g}-{c.timesteps[-1]:g}" for c in curves)
        )
    steps = np.unique(np.concatenate([c.timesteps for c in curves]))
    steps = steps[(steps >= start) & (steps <= stop)]
    values = np.array([np.interp(steps, c.timesteps, getattr(c, metric)) for c in curves])
    return steps, values.mean(axis=0), values.std(axis=0)


def plot_learning_curves(curves: Sequence[RunCurve], *, title: str | None = None) -> Figure:
    """Held-out success rate and mean return against steps: one curve per env and algorithm.

    Each curve is the mean over its runs, with a band of one standard deviation where it
    has several; the legend gives the number of runs.

    Args:
        curves: the runs (``read_run``).
        title: the figure's title.

    Raises:
        ValueError: no runs.
    """
    if not curves:
        raise ValueError("plot_learning_curves needs at least one run")
    from vsgym.plotting import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    labels = {"success_rate": "held-out success rate (%)", "mean_reward": "held-out mean return"}
    for (env_id, algo), runs in group_runs(curves).items():
        label = (
            f"{algo.upper()} on {env_id.split('/')[-1]} ({len(runs)} run{'s' * (len(runs) > 1)})"
        )
        for ax, metric in zip(axes, METRICS):
            steps, mean, std = mean_band(runs, metric)
            scale = 100.0 if metric == "success_rate" else 1.0
            (line,) = ax.plot(steps, scale * mean, marker="o", markersize=3, label=label)
            if len(runs) > 1:
                low, high = mean - std, mean + std
                if metric == "success_rate":
                    low, high = np.clip(low, 0.0, 1.0), np.clip(high, 0.0, 1.0)
                ax.fill_between(steps, scale * low, scale * high, color=line.get_color(), alpha=0.2)
    for ax, metric in zip(axes, METRICS):
        ax.set_xlabel("environment steps")
        ax.set_ylabel(labels[metric])
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-2, 102)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title or "learning curves: mean over runs, band of one standard deviation")
    fig.tight_layout()
    return fig
