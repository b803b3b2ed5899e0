"""Train an SB3 agent on a vsgym env: run folders, checkpoints, evaluation, resume.

A run lives in ``<log_folder>/<algo>/<env-name>_<n>/`` (``env-name``: the id with ``/``
replaced by ``-``, ``n`` one more than the last run of that env and algo)::

    config.yml          the merged hyperparameters the run uses (also on resume)
    args.yml            the parsed arguments (args-resume-<k>.yml for the k-th resume)
    command.txt         the command lines, one per invocation
    tensorboard/<ALGO>_1/   TensorBoard events; a resumed run keeps writing here
    monitor/<rank>.monitor.csv   training episodes (continued on resume)
    checkpoints/model_<steps>_steps.zip (+ model_replay_buffer_<steps>_steps.pkl, SAC, TQC)
    evaluations.json    every evaluation on the held-out seeds (steps, success rate,
                        return, final errors, wall time) and the wall time of each
                        invocation (``segments``): ``vsgym plot`` draws it
    best_model.zip      the model of the best evaluation: success rate, then mean return
    model.zip           the final model (each zip holds its observation statistics:
                        ``vsgym.training.agents``; ``<stem>_vecnormalize.pkl`` beside it)
    <env-name>/config.yml, vecnormalize.pkl   rl-zoo3's layout for the best model:
                        ``python -m rl_zoo3.enjoy ... --load-best`` normalizes with them
    best_model.json, model.json   their records (``write_records``): env id, algorithm,
                        command, budget, wall time, evaluations, hyperparameters
    final_evaluation.json   the best model on the test seeds (``final_evaluation``), where
                        the run asked for it (``vsgym train`` does, ``--final-episodes``)

Every file is written atomically (temporary file and rename), so a run killed at any time
leaves complete files behind; ``resume`` continues from the last checkpoint with the
same TensorBoard log and step counter. What the killed run did after that checkpoint is
abandoned, and so are its logs: the monitor files keep the episodes that ended by the
checkpoint (their ``t`` column goes on from the header's ``t_start``),
``evaluations.json`` the evaluations up to it (``best_model.zip`` is the kept best,
taken from its checkpoint, or none), and the TensorBoard writer purges the later
events (``purge_step``), so no abandoned step is counted twice.

Seeds: training env ``k`` is seeded ``seed + k`` (``+ n_envs`` for each resume, so a
resumed run does not replay its first episodes); evaluation episode ``k`` is reset with
``EVAL_SEED + k`` (held out, never a training seed), the protocol of ``vsgym evaluate``,
so every evaluation runs the same episodes and the best model is chosen on equal terms;
the final evaluation runs on ``TEST_SEED + k``, seeds neither training nor selection saw.

The env trained is exactly ``gym.make(env_id, **env_kwargs)`` with the ``env_kwargs``
given here (``--env-kwargs``): hyperparameter files hold no env settings.

(Over 500 lines: the run folder, the checkpoints, the evaluation callback, the records
beside the models and the resume that truncates the logs all act on one run-folder
layout.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import shlex
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vsgym.io import atomic_write, write_json
from vsgym.training.algorithms import get_algorithm, normalization_file, trainable_algorithm
from vsgym.training.config import (
    apply_overrides,
    config_to_dict,
    load_hyperparams,
    make_config,
    model_kwargs,
)

__all__ = [
    "EVAL_SEED",
    "TEST_SEED",
    "evaluate_model",
    "final_evaluation",
    "write_records",
    "training_cost",
    "TrainResult",
    "train",
    "make_env",
    "run_dir_name",
    "latest_run_dir",
    "latest_checkpoint",
]

EVAL_SEED = 10_000
"""The first evaluation seed (episode k: ``EVAL_SEED + k``); training seeds stay below it."""
TEST_SEED = 20_000
"""The first seed of the final evaluation; the evaluation episodes stay below it."""

_CKPT = re.compile(r"^model_(\d+)_steps\.zip$")


@dataclass(frozen=True)
class TrainResult:
    """What a training run produced.

    Attributes:
        run_dir: the run folder.
        model: the trained SB3 model.
        num_timesteps: environment steps done in total (over every resume).
        resumed_from: the checkpoint a resumed run started from, else None.
        final_evaluation: the summary of ``final_evaluation`` where it ran, else None.
    """

    run_dir: Path
    model: Any
    num_timesteps: int
    resumed_from: Path | None = None
    final_evaluation: dict[str, Any] | None = None


def make_env(env_id: str, **kwargs: Any):
    """``gym.make`` after registering the vsgym ids (importable in subprocess workers)."""
    import gymnasium as gym

    import vsgym.envs  # noqa: F401  (registers the ids)

    return gym.make(env_id, **kwargs)


def run_dir_name(env_id: str) -> str:
    """The folder name of an env id (``vsgym/PinholeServo-v0`` -> ``vsgym-PinholeServo-v0``)."""
    return env_id.replace("/", "-").replace(":", "-")


def _runs(log_folder: Path, algo: str, env_id: str) -> list[tuple[int, Path]]:
    base = Path(log_folder) / algo
    pattern = re.compile(rf"^{re.escape(run_dir_name(env_id))}_(\d+)$")
    found = []
    if base.is_dir():
        for p in base.iterdir():
            m = pattern.match(p.name)
            if m and p.is_dir():
                found.append((int(m.group(1)), p))
    return sorted(found)


def _next_run_dir(log_folder: Path, algo: str, env_id: str) -> Path:
    """The run folder after the highest-numbered one of ``env_id`` and ``algo``."""
    runs = _runs(log_folder, algo, env_id)
    return Path(log_folder) / algo / f"{run_dir_name(env_id)}_{runs[-1][0] + 1 if runs else 1}"


def latest_run_dir(log_folder: str | os.PathLike, algo: str, env_id: str) -> Path | None:
    """The run folder of ``env_id`` and ``algo`` with the highest number, else None."""
    runs = _runs(Path(log_folder), algo, env_id)
    return runs[-1][1] if runs else None


def latest_checkpoint(run_dir: str | os.PathLike) -> tuple[int, Path] | None:
    """(steps, path) of the most advanced model checkpoint of a run, else None."""
    folder = Path(run_dir) / "checkpoints"
    found = []
    if folder.is_dir():
        for p in folder.iterdir():
            m = _CKPT.match(p.name)
            if m:
                found.append((int(m.group(1)), p))
    return max(found) if found else None


def _write_yaml(path: Path, data: Mapping[str, Any]) -> Path:
    import yaml

    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            yaml.safe_dump(dict(data), fh, sort_keys=False)

    return atomic_write(path, write)


def _read_yaml(path: Path) -> dict[str, Any]:
    import yaml

    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh) or {}


def _append_command(run_dir: Path, command: str) -> None:
    path = run_dir / "command.txt"
    old = path.read_text(encoding="utf-8") if path.exists() else ""

    def write(tmp: str) -> None:
        Path(tmp).write_text(old + command + "\n", encoding="utf-8")

    atomic_write(path, write)


def _truncate_logs(run_dir: Path, steps: int, n_envs: int) -> dict[int | str, float]:
    """Drop what a killed run logged after its checkpoint at ``steps`` (module docstring).

    Returns:
        The ``t_start`` of each rank's monitor file (and of ``BATCHED_MONITOR``), for its
        resumed monitor.
    """
    import json

    per_env = steps // n_envs  # every env stepped num_timesteps / n_envs times
    counts = run_dir / "checkpoints" / f"model_{steps}_steps.monitor.json"
    batched_rows = (
        json.loads(counts.read_text(encoding="utf-8")).get(BATCHED_MONITOR)
        if counts.is_file()
        else None
    )
    starts: dict[int | str, float] = {}
    for path in sorted((run_dir / "monitor").glob("*.monitor.csv")):
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
        if len(lines) < 2 or not lines[0].startswith("#"):
            continue
        if path.name == BATCHED_MONITOR:  # every sub-env's episodes: the checkpoint's count
            kept = lines[: 2 + (len(lines) - 2 if batched_rows is None else batched_rows)]
        else:  # one env's episodes, in order: those that ended by its share of the steps
            kept, total = lines[:2], 0
            columns = lines[1].strip().split(",")
            for line in lines[2:]:
                total += int(float(dict(zip(columns, line.strip().split(",")))["l"]))
                if total > per_env:
                    break
                kept.append(line)
        if len(kept) < len(lines):
            atomic_write(path, lambda tmp, kept=kept: Path(tmp).write_text("".join(kept)))
        rank = path.name.split(".")[0]
        if rank.isdigit() or path.name == BATCHED_MONITOR:
            key = int(rank) if rank.isdigit() else BATCHED_MONITOR
            starts[key] = float(json.loads(lines[0][1:])["t_start"])
    record = run_dir / "evaluations.json"
    if record.is_file():
        evaluations = json.loads(record.read_text(encoding="utf-8"))
        history = evaluations["evaluations"]
        kept_evals = [r for r in history if r["timesteps"] <= steps]
        if len(kept_evals) < len(history):
            best = None
            for r in kept_evals:  # the callback's rule
                if _better(r, best):
                    best = r
            old = evaluations.get("best")
            if old is not None and old["timesteps"] > steps:  # its model was abandoned
                source = (
                    None
                    if best is None
                    else (run_dir / "checkpoints" / f"model_{best['timesteps']}_steps.zip")
                )
                target = run_dir / "best_model.zip"
                if source is not None and source.is_file():
                    for src, dst in (  # the statistics first, as _save_model writes them
                        (normalization_file(source), normalization_file(target)),
                        (source, target),
                    ):
                        if src.is_file():
                            data = src.read_bytes()
                            atomic_write(dst, lambda tmp, d=data: Path(tmp).write_bytes(d))
                else:
                    for path in (target, run_dir / "best_model.json"):
                        path.unlink(missing_ok=True)
                    normalization_file(target).unlink(missing_ok=True)
                    best = None
            evaluations.update(evaluations=kept_evals, best=best)
            write_json(record, evaluations)
    return starts


def _logger(run_dir: Path, name: str, purge_step: int | None, verbose: int):
    """SB3's logger of ``tensorboard/<ALGO>_1``; a resumed run purges events from ``purge_step``."""
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat, make_output_format
    from torch.utils.tensorboard import SummaryWriter

    folder = str(run_dir / "tensorboard" / f"{name}_1")
    board = TensorBoardOutputFormat(folder)
    if purge_step is not None:
        board.writer.close()
        board.writer = SummaryWriter(log_dir=folder, purge_step=purge_step)
    formats = [board] + ([make_output_format("stdout", folder)] if verbose >= 1 else [])
    return Logger(folder=folder, output_formats=formats)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block ends: a checkpoint is never cut mid-write.

    (torch's zip writer, interrupted inside ``torch.save``, fails on its next write with
    "unexpected pos" instead of stopping.) A signal that came meanwhile is delivered to its
    handler when the block ends. Outside the main thread (no handlers) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: held.append(signum)) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if held:
            handler = previous[held[0]]
            if callable(handler):
                handler(held[0], None)
            elif handler == signal.SIG_DFL or held[0] == signal.SIGINT:
                signal.raise_signal(held[0])


def _save_model(model: Any, path: Path) -> Path:
    """Save the ``VecNormalize`` statistics (where the run has them), then the model zip.

    Each atomically. The zip holds its observation statistics itself (JSON,
    ``vsgym.training.agents``: what evaluation and ``load_agent`` read); the
    ``VecNormalize`` file beside it (``normalization_file``) keeps the whole state,
    reward statistics included, for ``--resume``.
    """
    from vsgym.training.agents import ObservationNormalization, embed_normalization

    norm = model.get_vec_normalize_env()
    obs_norm = None if norm is None else ObservationNormalization.of_vec_normalize(norm)

    def write(tmp: str) -> None:
        model.save(tmp)
        if obs_norm is not None:
            embed_normalization(tmp, obs_norm)

    with _signals_held():
        if norm is not None:
            atomic_write(normalization_file(path), lambda tmp: norm.save(tmp))
        return atomic_write(path, write)


def _zoo_stats(run_dir: Path, env_id: str) -> None:
    """rl-zoo3's layout beside ``best_model.zip``, for ``python -m rl_zoo3.enjoy --load-best``.

    enjoy reads ``<run>/<env folder>/config.yml`` (the run's hyperparameters, whose
    ``normalize`` tells it to normalize) and ``vecnormalize.pkl`` there: the best model's
    statistics. Without them it would run a normalized model on raw observations.
    """
    folder = run_dir / run_dir_name(env_id)
    folder.mkdir(exist_ok=True)
    config = (run_dir / "config.yml").read_bytes()
    atomic_write(folder / "config.yml", lambda tmp: Path(tmp).write_bytes(config))
    stats = normalization_file(run_dir / "best_model.zip")
    if stats.is_file():
        data = stats.read_bytes()
        atomic_write(folder / "vecnormalize.pkl", lambda tmp: Path(tmp).write_bytes(data))
    else:
        (folder / "vecnormalize.pkl").unlink(missing_ok=True)


def _save_checkpoint(model: Any, folder: Path) -> Path:
    """Save the replay buffer (off-policy) first, then the model (``_save_model``).

    A model checkpoint that exists therefore always has its replay buffer beside it.
    """
    steps = model.num_timesteps
    with _signals_held():  # the buffer, the count and the model: one checkpoint
        if getattr(model, "replay_buffer", None) is not None:
            atomic_write(
                folder / f"model_replay_buffer_{steps}_steps.pkl",
                lambda tmp: model.save_replay_buffer(tmp),
            )
        rows = _batched_monitor_rows(model)
        if rows is not None:  # where a resume cuts the one file of every sub-env
            write_json(folder / f"model_{steps}_steps.monitor.json", {BATCHED_MONITOR: rows})
        return _save_model(model, folder / f"model_{steps}_steps.zip")


BATCHED_MONITOR = "batched.monitor.csv"
"""The monitor file of a ``--vec batched`` run: the episodes of every sub-env, in order."""


def _batched_monitor_rows(model: Any) -> int | None:
    """Episodes written so far to the batched run's monitor file (None: not such a run)."""
    from stable_baselines3.common.vec_env import VecMonitor

    env = model.get_env()
    while env is not None:
        writer = getattr(env, "results_writer", None) if isinstance(env, VecMonitor) else None
        if writer is not None:
            writer.file_handler.flush()
            with open(writer.file_handler.name, encoding="utf-8") as fh:
                return sum(1 for _ in fh) - 2  # the JSON header and the column names
        env = getattr(env, "venv", None)
    return None


def _better(record: Mapping[str, Any], best: Mapping[str, Any] | None) -> bool:
    """The selection rule of the best model: a higher success rate, then a higher return.

    Strictly better only: among equal evaluations the first is kept.
    """
    if best is None:
        return True
    return (record["success_rate"], record["mean_reward"]) > (
        best["success_rate"],
        best["mean_reward"],
    )


def evaluate_model(model: Any, env: Any, episodes: int, seed: int) -> dict[str, Any]:
    """Run ``model`` deterministically for ``episodes`` episodes, episode k seeded ``seed + k``.

    The protocol of ``vsgym evaluate`` (``vsgym.envs.evaluation.run_episode``, the suite's
    one rollout loop, one seed per episode): the evaluations of a run at ``EVAL_SEED``
    are what ``vsgym evaluate --model ... --seed 10000 --episodes <eval_episodes>`` gives.

    Args:
        model: an SB3 model; where its env is a ``VecNormalize``, observations are
            normalized with its current statistics (as ``ModelPolicy`` does from the
            statistics saved beside the zip).
        env: the env, wrapped in ``gymnasium.wrappers.RecordEpisodeStatistics``.
        episodes: number of episodes.
        seed: the seed of episode 0.

    Returns:
        Mean and spread of the return, the success rate (``info["is_success"]``), the
        median final pose errors, and each episode's return, length and success.
    """
    import numpy as np

    from vsgym.envs.evaluation import run_episode

    norm = model.get_vec_normalize_env()  # the training statistics, not updated here

    def policy(obs):
        if norm is not None:
            obs = norm.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    rewards, lengths, success, t_err, r_err = [], [], [], [], []
    for k in range(episodes):
        last = run_episode(env, policy, seed + k)[-1]
        rewards.append(float(last["episode"]["r"]))
        lengths.append(int(last["episode"]["l"]))
        success.append(bool(last.get("is_success", False)))
        t_err.append(float(last.get("pose_error_m", np.nan)))
        r_err.append(float(last.get("rotation_error_deg", np.nan)))
    return {
        "mean_reward": float(np.mean(rewards)),
        "std_reward": float(np.std(rewards)),
        "mean_ep_length": float(np.mean(lengths)),
        "success_rate": float(np.mean(success)),
        "median_final_translation_error_m": float(np.median(t_err)),
        "median_final_rotation_error_deg": float(np.median(r_err)),
        "episode_rewards": rewards,
        "episode_lengths": lengths,
        "episode_success": success,
    }


def _callbacks(
    run_dir: Path,
    env_id: str,
    eval_env: Any,
    save_freq: int,
    eval_freq: int,
    eval_episodes: int,
    n_envs: int,
    evaluations: dict[str, Any],
    clock: Any,
    on_best: Any,
):
    """The checkpoint and held-out evaluation callbacks (SB3 classes, atomic writes).

    ``clock()`` is the run's wall time so far (every invocation); ``on_best()`` runs after
    a new ``best_model.zip`` is written (it writes its record).
    """
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

    class AtomicCheckpoint(CheckpointCallback):
        """CheckpointCallback whose files are written atomically, buffer first."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                _save_checkpoint(self.model, Path(self.save_path))
            return True

    class HeldOutEval(BaseCallback):
        """Evaluation on the held-out seeds ``EVAL_SEED + k`` (``evaluate_model``).

        Every evaluation runs the same episodes, so the best model (``_better``: success
        rate, then return) is chosen on equal terms.
        """

        def __init__(self) -> None:
            super().__init__()
            self.freq = max(eval_freq // n_envs, 1)
            self.best = evaluations.get("best")  # a resumed run keeps it unless beaten

        def _on_step(self) -> bool:
            if self.n_calls % self.freq != 0:
                return True
            result = evaluate_model(self.model, eval_env, eval_episodes, EVAL_SEED)
            record = {
                "timesteps": int(self.num_timesteps),
                "wall_time_s": round(clock(), 3),
                **result,
            }
            for key in ("mean_reward", "mean_ep_length", "success_rate"):
                self.logger.record(f"eval/{key}", record[key])
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
            self.logger.dump(self.num_timesteps)
            evaluations["evaluations"].append(record)
            if _better(record, self.best):
                self.best = record
                _save_model(self.model, run_dir / "best_model.zip")
                _zoo_stats(run_dir, env_id)
                evaluations["best"] = record
                on_best()
            write_json(run_dir / "evaluations.json", evaluations)
            return True

    checkpoint = AtomicCheckpoint(
        save_freq=max(save_freq // n_envs, 1), save_path=str(run_dir / "checkpoints")
    )
    return checkpoint, HeldOutEval()


def _versions() -> dict[str, str]:
    """The versions of vsgym and of the learning stack, for a model's record."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("vsgym", "stable-baselines3", "sb3-contrib", "torch", "gymnasium", "pybullet"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def _summary(record: Mapping[str, Any]) -> dict[str, Any]:
    """An evaluation without its per-episode lists (the records' ``evaluations``)."""
    return {k: v for k, v in record.items() if not k.startswith("episode_")}


def write_records(
    run_dir: Path,
    env_id: str,
    algo: str,
    config: Any,
    evaluations: Mapping[str, Any],
    timesteps_trained: int | None = None,
) -> list[Path]:
    """Write ``model.json`` / ``best_model.json`` beside the run's zips that exist.

    A record says what its model is and how it was made: env id and ``env_kwargs``
    (``gym.make(env_id, **env_kwargs)`` is the env it ran on), algorithm, the command
    lines, budget and steps trained, wall time over every invocation (a killed one counts
    up to its last evaluation), the evaluations (summaries) and the best one, the
    hyperparameters, the final held-out evaluation where one ran
    (``final_evaluation.json``) and the package versions. ``vsgym evaluate --model`` and
    ``ModelPolicy`` read the algorithm from it.

    Args:
        run_dir: the run folder.
        env_id: the env id.
        algo: the algorithm's name.
        config: the run's typed config.
        evaluations: the content of ``evaluations.json``.
        timesteps_trained: the final model's step counter (None: no final model yet).

    Returns:
        The records written.
    """
    import json

    commands_file = run_dir / "command.txt"
    commands = (
        commands_file.read_text(encoding="utf-8").splitlines() if commands_file.exists() else []
    )
    final_file = run_dir / "final_evaluation.json"
    final = json.loads(final_file.read_text(encoding="utf-8")) if final_file.is_file() else None
    best = evaluations.get("best")
    common = {
        "env_id": env_id,
        "env_kwargs": dict(config.env_kwargs),
        "algo": algo,
        "command": commands[-1] if commands else None,
        "commands": commands,
        "timesteps": config.n_timesteps,
        "wall_time_s": round(sum(s["wall_time_s"] for s in evaluations.get("segments", [])), 3),
        "eval_seed": EVAL_SEED,
        "eval_episodes": evaluations.get("eval_episodes"),
        "best_evaluation": None if best is None else _summary(best),
        "evaluations": [_summary(r) for r in evaluations["evaluations"]],
        "hyperparameters": config_to_dict(config),
        "versions": _versions(),
    }
    written = []
    models = {
        "model": ("the final model", timesteps_trained),
        "best_model": (
            "the best evaluation on the held-out seeds (success rate, then mean return)",
            None if best is None else best["timesteps"],
        ),
    }
    for name, (what, steps) in models.items():
        if steps is None or not (run_dir / f"{name}.zip").is_file():
            continue
        record = {
            "model": f"{name}.zip: {what}",
            **common,
            "timesteps_trained": steps,
            "final_evaluation": final if final and final.get("model") == f"{name}.zip" else None,
        }
        written.append(write_json(run_dir / f"{name}.json", record))
    return written


def training_cost(model: str | os.PathLike) -> dict[str, Any]:
    """What training the model of ``model`` cost: episodes where its run folder says, else steps.

    Episodes: the rows of the run folder's ``monitor/*.monitor.csv`` beside the zip (every
    training episode the run ended, the run that made its best and its final model, so
    both cost the same). Without monitor files (a shipped model, a moved zip), the steps
    of its record ``<model>.json``: ``budget_timesteps`` of a shipped record, else the
    ``timesteps_trained`` that ``write_records`` writes (unit "timesteps", not episodes).

    Returns:
        ``{"what": "training", "value": n, "unit": "episodes" | "timesteps", "source": path}``;
        value and source None where neither is there.
    """
    import json

    path = Path(model)
    monitors = sorted((path.parent / "monitor").glob("*.monitor.csv"))
    if monitors:
        # two header lines (the JSON comment, the column names), then one row per episode
        rows = [
            line
            for m in monitors
            for line in m.read_text(encoding="utf-8").splitlines()[2:]
            if line.strip()
        ]
        source = str(monitors[0].parent)
        return {"what": "training", "value": len(rows), "unit": "episodes", "source": source}
    record = path.with_suffix(".json")
    steps = None
    if record.is_file():
        doc = json.loads(record.read_text(encoding="utf-8"))
        steps = doc.get("budget_timesteps", doc.get("timesteps_trained"))
    return {
        "what": "training",
        "value": None if steps is None else int(steps),
        "unit": "timesteps",
        "source": None if steps is None else str(record),
    }


def run_model(run_dir: str | os.PathLike) -> Path:
    """A run folder's model to evaluate: ``best_model.zip``, else the final ``model.zip``."""
    best = Path(run_dir) / "best_model.zip"
    return best if best.is_file() else Path(run_dir) / "model.zip"


def final_evaluation(
    run_dir: Path, env_id: str, env_kwargs: Mapping[str, Any], episodes: int
) -> dict[str, Any]:
    """Evaluate the run's best model (else its final one) on the test seeds, as ``evaluate``.

    ``vsgym.envs.evaluation.evaluate_policy`` with the model as policy, episodes seeded
    ``TEST_SEED + k``: held out from training (seeds below ``EVAL_SEED``) and from the
    selection of the best model (``EVAL_SEED`` onwards). Writes ``final_evaluation.json``
    (``vsgym evaluate --json``'s document, with the model's file name).

    Returns:
        The summary.
    """
    from vsgym.envs.evaluation import evaluate_policy
    from vsgym.envs.policies import ModelPolicy

    model = run_model(run_dir)
    result = evaluate_policy(
        env_id, ModelPolicy(model), episodes, seed=TEST_SEED, env_kwargs=dict(env_kwargs)
    )
    summary = {"model": model.name, **result.summary()}
    write_json(run_dir / "final_evaluation.json", summary)
    return summary


RUN_DEFAULTS: dict[str, Any] = {
    "eval_freq": 10_000,
    "eval_episodes": 10,
    "save_freq": 10_000,
    "final_episodes": 0,
    "vec": "pybullet",
}
"""``train``'s run arguments where a new run leaves them None (a resumed run keeps its own)."""


def _check_run_arguments(
    timesteps, n_envs, eval_freq, eval_episodes, save_freq, final_episodes, vec, seed
) -> None:
    """The run arguments' types and ranges (None: not given)."""
    for name, value in (
        ("timesteps", timesteps),
        ("n_envs", n_envs),
        ("eval_freq", eval_freq),
        ("eval_episodes", eval_episodes),
        ("save_freq", save_freq),
    ):
        if value is not None and (
            not isinstance(value, int) or isinstance(value, bool) or value <= 0
        ):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if eval_episodes is not None and eval_episodes > TEST_SEED - EVAL_SEED:
        raise ValueError(
            f"eval_episodes must be at most {TEST_SEED - EVAL_SEED} (its seeds stay below the "
            f"test seeds {TEST_SEED}+), got {eval_episodes}"
        )
    if final_episodes is not None and (
        not isinstance(final_episodes, int) or isinstance(final_episodes, bool)
        or final_episodes < 0
    ):  # fmt: skip
        raise ValueError(f"final_episodes must be a non-negative integer, got {final_episodes!r}")
    if vec is not None and vec not in ("pybullet", "batched"):
        raise ValueError(f"vec must be 'pybullet' or 'batched', got {vec!r}")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or seed < 0):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")


def train(
    env_id: str,
    algo: str,
    *,
    timesteps: int | None = None,
    seed: int | None = None,
    n_envs: int | None = None,
    log_folder: str | os.PathLike = "logs",
    hyperparams: str | os.PathLike | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    eval_freq: int | None = None,
    eval_episodes: int | None = None,
    save_freq: int | None = None,
    resume: bool | str | os.PathLike = False,
    progress_bar: bool = False,
    verbose: int = 0,
    args: Mapping[str, Any] | None = None,
    command: str | None = None,
    callbacks: Sequence[Any] = (),
    overrides: Mapping[str, Any] | None = None,
    run_dir: str | os.PathLike | None = None,
    final_episodes: int | None = None,
    vec: str | None = None,
) -> TrainResult:
    """Train (or resume) an SB3 agent on a vsgym env.

    Args:
        env_id: an id of ``vsgym.envs.ENV_IDS`` or ``vsgym.envs.MODEL_ENV_IDS``; the env
            trained is ``gym.make(env_id, **env_kwargs)``.
        algo: a name of ``ALGOS`` ("ppo", "sac", "tqc"; any case).
        timesteps: the run's total budget in env steps (default: ``n_timesteps`` of the
            config); a resumed run trains until its step counter reaches it.
        seed: seed of the training envs (env k gets ``seed + k``) and of the model
            (default 0; a resumed run keeps its own).
        n_envs: parallel training envs (SubprocVecEnv when > 1; default: the config's).
        log_folder: the root of the run folders.
        hyperparams: a yml file in the ``hyperparams/<algo>.yml`` layout instead of the
            packaged one.
        env_kwargs: env arguments (recorded in ``config.yml``'s ``env_kwargs``).
        eval_freq: env steps between evaluations on the held-out seeds.
        eval_episodes: episodes per evaluation (at most ``TEST_SEED - EVAL_SEED``).
        save_freq: env steps between checkpoints.
        resume: True to continue the latest run of this env and algo, or a run folder;
            the run keeps its config and its recorded arguments (``args.yml``): an argument
            left None takes the recorded value, one given must equal it;
            ``timesteps``, when given, is its new total budget.
        progress_bar: show SB3's progress bar (tqdm and rich).
        verbose: SB3 verbosity.
        args: the parsed arguments to save as ``args.yml`` (default: this call's).
        command: the command line to append to ``command.txt`` (default: ``sys.argv``).
        callbacks: more SB3 callbacks.
        overrides: hyperparameters on top of the file's entry, checked like it
            (``{"learning_rate": 1e-3, "policy_kwargs.net_arch": [32, 32]}``: a dotted
            key sets one entry of a nested mapping); a new run only.
        run_dir: the folder of a new run (must not exist yet), instead of the next
            ``<log_folder>/<algo>/<env-name>_<n>`` (``vsgym sweep`` names its runs).
        final_episodes: episodes of the final evaluation of the best model on the test
            seeds (``final_evaluation``); 0 for none.
        vec: "pybullet" (``n_envs`` PyBullet envs) or "batched" (the ``n_envs`` sub-envs
            of ``vsgym.envs.batched`` stepped together in numpy, feature servo ids only;
            the evaluations stay on the PyBullet env).

    ``eval_freq``, ``eval_episodes``, ``save_freq``, ``final_episodes`` and ``vec`` left None
    take ``RUN_DEFAULTS`` in a new run and the recorded values on resume.

    Returns:
        The run folder, the model, its step counter and the final evaluation.

    Raises:
        ValueError: an unknown env id or algorithm, a non-positive budget, frequency or
            count, a seed that would reach the evaluation seeds, a resume without a run or
            checkpoint, or resume arguments that contradict the run's config.
    """
    from vsgym.envs import ENV_IDS, MODEL_ENV_IDS

    if env_id not in ENV_IDS + MODEL_ENV_IDS:
        raise ValueError(f"env must be one of {', '.join(ENV_IDS + MODEL_ENV_IDS)}; got {env_id!r}")
    algo = trainable_algorithm(algo).name  # the registry's lower-case name: "PPO" is "ppo"
    cls = get_algorithm(algo).sb3_class()
    _check_run_arguments(timesteps, n_envs, eval_freq, eval_episodes, save_freq,
                         final_episodes, vec, seed)  # fmt: skip
    log_folder = Path(log_folder)
    if resume:
        recorded_dir = latest_run_dir(log_folder, algo, env_id) if resume is True else Path(resume)
        if recorded_dir is not None and (recorded_dir / "args.yml").is_file():
            recorded = _read_yaml(recorded_dir / "args.yml")
            given = dict(eval_freq=eval_freq, eval_episodes=eval_episodes, save_freq=save_freq,
                         final_episodes=final_episodes, vec=vec)  # fmt: skip
            clashes = [
                f"{name}={value!r} (the run has {recorded.get(name, RUN_DEFAULTS[name])!r})"
                for name, value in given.items()
                if value is not None and value != recorded.get(name, RUN_DEFAULTS[name])
            ]
            if clashes:
                raise ValueError(
                    f"a resumed run keeps its recorded arguments ({recorded_dir / 'args.yml'}); "
                    f"these differ: {'; '.join(clashes)}"
                )
            eval_freq, eval_episodes, save_freq, final_episodes, vec = (
                recorded.get(name, RUN_DEFAULTS[name]) for name in given
            )
    defaults = RUN_DEFAULTS
    eval_freq = defaults["eval_freq"] if eval_freq is None else eval_freq
    eval_episodes = defaults["eval_episodes"] if eval_episodes is None else eval_episodes
    save_freq = defaults["save_freq"] if save_freq is None else save_freq
    final_episodes = defaults["final_episodes"] if final_episodes is None else final_episodes
    vec = defaults["vec"] if vec is None else vec
    # the recorded ones too (an older record, or one edited by hand)
    _check_run_arguments(timesteps, n_envs, eval_freq, eval_episodes, save_freq,
                         final_episodes, vec, seed)  # fmt: skip
    resolved = dict(eval_freq=eval_freq, eval_episodes=eval_episodes, save_freq=save_freq,
                    final_episodes=final_episodes, vec=vec)  # fmt: skip
    if args is not None:
        args = {**args, **resolved}
    if args is None:
        args = {
            "env": env_id,
            "algo": algo,
            "timesteps": timesteps,
            "seed": seed,
            "n_envs": n_envs,
            "log_folder": str(log_folder),
            "hyperparams": None if hyperparams is None else str(hyperparams),
            "env_kwargs": dict(env_kwargs or {}),
            "eval_freq": eval_freq,
            "eval_episodes": eval_episodes,
            "save_freq": save_freq,
            "final_episodes": final_episodes,
            "resume": resume if isinstance(resume, bool) else str(resume),
            "vec": vec,
        }
    command = command if command is not None else shlex.join(sys.argv)
    if resume and (overrides or run_dir is not None):
        raise ValueError("overrides and run_dir are for a new run, not with resume")

    numbered = False  # a new run's folder numbered here, not given
    if resume:
        run_dir = latest_run_dir(log_folder, algo, env_id) if resume is True else Path(resume)
        if run_dir is None or not (run_dir / "config.yml").is_file():
            raise ValueError(
                f"no run of {algo} on {env_id} under {str(log_folder)!r} to resume"
                if run_dir is None
                else f"{str(run_dir)!r} is not a run folder (no config.yml)"
            )
        ckpt = latest_checkpoint(run_dir)
        if ckpt is None:
            raise ValueError(f"run {str(run_dir)!r} has no checkpoint yet: start a new run")
        saved = _read_yaml(run_dir / "config.yml")
        saved_args = _read_yaml(run_dir / "args.yml")
        saved_seed = int(saved_args.get("seed") or 0)
        clashes = [
            f"{name}={value!r} (the run has {saved_value!r})"
            for name, value, saved_value in (
                ("env", env_id, saved_args.get("env", env_id)),
                ("algo", algo, saved_args.get("algo", algo)),
                ("n_envs", n_envs, saved["n_envs"]),
                ("seed", seed, saved_seed),
            )
            if value is not None and value != saved_value
        ]
        if hyperparams is not None:
            clashes.append(f"hyperparams={str(hyperparams)!r} (the run keeps its config.yml)")
        for key, value in (env_kwargs or {}).items():
            if saved["env_kwargs"].get(key, value) != value or key not in saved["env_kwargs"]:
                clashes.append(f"env_kwargs {key}={value!r} (the run has {saved['env_kwargs']})")
        if clashes:
            raise ValueError(
                f"a resumed run keeps its config; these arguments differ: {'; '.join(clashes)}"
            )
        if timesteps is not None and timesteps <= ckpt[0]:
            raise ValueError(
                f"timesteps {timesteps} is not above the {ckpt[0]} steps of the last "
                f"checkpoint of {str(run_dir)!r}: give the run's new total budget"
            )
        seed = saved_seed
        if timesteps is not None:
            saved["n_timesteps"] = timesteps
        config = make_config(algo, saved, where=str(run_dir / "config.yml"))
        n_resume = 1 + sum(1 for _ in run_dir.glob("args-resume-*.yml"))
    else:
        seed = 0 if seed is None else seed
        config = load_hyperparams(algo, env_id, hyperparams)
        given: dict[str, Any] = {}
        if timesteps is not None:
            given["n_timesteps"] = timesteps
        if n_envs is not None:
            given["n_envs"] = n_envs
        if env_kwargs:
            given["env_kwargs"] = {**config.env_kwargs, **env_kwargs}
        config = dataclasses.replace(config, **given)
        if overrides:
            config = apply_overrides(config, algo, overrides)
        numbered = run_dir is None
        if numbered:
            run_dir = _next_run_dir(log_folder, algo, env_id)
        run_dir = Path(run_dir)
        if run_dir.exists():
            raise ValueError(f"run folder {str(run_dir)!r} exists already")
        n_resume = 0
        ckpt = None

    train_seed = seed + n_resume * config.n_envs
    if train_seed + config.n_envs > EVAL_SEED:
        raise ValueError(
            f"seed {seed} with {config.n_envs} envs reaches the held-out evaluation seeds "
            f"(>= {EVAL_SEED}); use a smaller seed"
        )
    # check the env arguments first: a bad one fails here, with its name, before any file
    probe = make_env(env_id, **config.env_kwargs)
    try:  # and a reset: arguments the constructor takes can still leave no start pose
        probe.reset(seed=train_seed)
    except RuntimeError as exc:
        raise ValueError(f"{env_id} with env_kwargs {config.env_kwargs}: {exc}") from None
    finally:
        probe.close()
    if vec == "batched":
        from vsgym.envs.sb3_vec import make_batched_vec_env

        batched = make_batched_vec_env(env_id, config.n_envs, seed=train_seed, **config.env_kwargs)
    t_starts = _truncate_logs(run_dir, ckpt[0], config.n_envs) if resume else {}
    if resume and (run_dir / "best_model.zip").is_file():
        _zoo_stats(run_dir, env_id)  # the kept best's, after the truncation
    if resume:
        _write_yaml(run_dir / f"args-resume-{n_resume}.yml", args)
    else:
        while True:
            try:
                run_dir.mkdir(parents=True, exist_ok=False)
                break
            except FileExistsError:
                taken, run_dir = run_dir, _next_run_dir(log_folder, algo, env_id)
                # numbered: a run started beside this one took it meanwhile, take the next
                if not numbered or run_dir == taken:  # given, or a file of that name
                    raise ValueError(f"run folder {str(taken)!r} exists already") from None
        _write_yaml(run_dir / "args.yml", args)
    _write_yaml(run_dir / "config.yml", config_to_dict(config))
    _append_command(run_dir, command)

    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec == "batched":
        from stable_baselines3.common.monitor import ResultsWriter
        from stable_baselines3.common.vec_env import VecMonitor

        # one monitor file for every sub-env; a resumed run appends to it, its t going on
        (run_dir / "monitor").mkdir(exist_ok=True)
        monitor = run_dir / "monitor" / BATCHED_MONITOR
        venv = VecMonitor(batched, filename=None if resume else str(monitor))
        if resume:
            if BATCHED_MONITOR in t_starts:
                venv.t_start = t_starts[BATCHED_MONITOR]
            new_file = not monitor.is_file()
            venv.results_writer = ResultsWriter(
                str(monitor),
                header={"t_start": venv.t_start, "env_id": str(env_id)},
                override_existing=new_file,
            )
    else:
        venv = make_vec_env(
            make_env,
            n_envs=config.n_envs,
            seed=train_seed,
            env_kwargs={"env_id": env_id, **config.env_kwargs},
            monitor_dir=str(run_dir / "monitor"),
            monitor_kwargs={"override_existing": not resume},
            vec_env_cls=SubprocVecEnv if config.n_envs > 1 else DummyVecEnv,
        )
    for rank, t_start in t_starts.items():  # the monitor's t goes on from its header
        if isinstance(rank, int) and rank < config.n_envs and vec != "batched":
            venv.set_attr("t_start", t_start, indices=[rank])
    if config.normalize:
        from stable_baselines3.common.vec_env import VecNormalize

        stats = None if ckpt is None else normalization_file(ckpt[1])
        if stats is not None and stats.is_file():  # the statistics go on from there
            try:
                venv = VecNormalize.load(str(stats), venv)
            except Exception as exc:  # noqa: BLE001  (a truncated or foreign pickle)
                venv.close()
                raise ValueError(
                    f"{stats} is unreadable ({type(exc).__name__}: {exc}): the run cannot "
                    "resume with its normalization; start a new run"
                ) from None
        else:
            if stats is not None:
                warnings.warn(
                    f"{stats} is missing: the resumed run starts new normalization statistics",
                    stacklevel=2,
                )
            options = config.normalize if isinstance(config.normalize, dict) else {}
            venv = VecNormalize(venv, gamma=config.gamma, **options)
    from gymnasium.wrappers import RecordEpisodeStatistics

    eval_env = RecordEpisodeStatistics(make_env(env_id, **config.env_kwargs))
    tb_folder = str(run_dir / "tensorboard")
    evaluations: dict[str, Any] = {
        "env_id": env_id,
        "algo": algo,
        "eval_seed": EVAL_SEED,
        "eval_episodes": eval_episodes,
        "best": None,
        "evaluations": [],
        "segments": [],
    }
    if resume and (run_dir / "evaluations.json").is_file():
        import json

        evaluations = json.loads((run_dir / "evaluations.json").read_text(encoding="utf-8"))
        evaluations.setdefault("segments", [])
    # this invocation's wall time, updated at every evaluation and at the end
    segment = {"command": command, "start_timesteps": 0 if ckpt is None else ckpt[0]}
    segment.update(end_timesteps=segment["start_timesteps"], wall_time_s=0.0)
    evaluations["segments"].append(segment)
    before = sum(s["wall_time_s"] for s in evaluations["segments"][:-1])
    started = time.monotonic()

    def clock() -> float:
        segment["wall_time_s"] = round(time.monotonic() - started, 3)
        return before + segment["wall_time_s"]

    def records(steps: int | None = None) -> None:
        write_records(run_dir, env_id, algo, config, evaluations, steps)

    if resume:  # the truncated logs' best model (or none) gets its record now
        records()
    model = None
    try:
        if ckpt is not None:
            model = cls.load(
                ckpt[1], env=venv, tensorboard_log=tb_folder, device="cpu", verbose=verbose
            )
            model.set_random_seed(train_seed)  # a resumed segment is reproducible too
            if getattr(model, "replay_buffer", None) is not None:
                buffer = ckpt[1].with_name(f"model_replay_buffer_{ckpt[0]}_steps.pkl")
                if buffer.is_file():
                    model.load_replay_buffer(buffer)
                else:
                    warnings.warn(
                        f"{buffer} is missing: the resumed {algo} starts with an empty "
                        "replay buffer",
                        stacklevel=2,
                    )
        else:
            model = cls(
                config.policy,
                venv,
                seed=seed,
                tensorboard_log=tb_folder,
                device="cpu",
                verbose=verbose,
                **model_kwargs(config),
            )
        purge = None if ckpt is None else ckpt[0] + 1  # events after the checkpoint go
        model.set_logger(_logger(run_dir, cls.__name__, purge, verbose))
        remaining = config.n_timesteps - model.num_timesteps
        if remaining <= 0:
            print(
                f"{run_dir}: already at {model.num_timesteps} of {config.n_timesteps} "
                "steps; nothing to train"
            )
        else:
            checkpoint, evaluation = _callbacks(
                run_dir,
                env_id,
                eval_env,
                save_freq,
                eval_freq,
                eval_episodes,
                config.n_envs,
                evaluations,
                clock,
                records,
            )
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="rich is experimental")
                    model.learn(
                        remaining,
                        callback=[checkpoint, evaluation, *callbacks],
                        tb_log_name=cls.__name__,
                        reset_num_timesteps=ckpt is None,
                        progress_bar=progress_bar,
                    )
            except KeyboardInterrupt as exc:
                _save_checkpoint(model, run_dir / "checkpoints")
                exc.run_dir = run_dir  # the CLI's continue command names it
                raise
            _save_checkpoint(model, run_dir / "checkpoints")
        _save_model(model, run_dir / "model.zip")
    finally:
        venv.close()
        eval_env.close()
        clock()
        segment["end_timesteps"] = None if model is None else int(model.num_timesteps)
        write_json(run_dir / "evaluations.json", evaluations)
    final = None
    if final_episodes > 0:
        final = final_evaluation(run_dir, env_id, config.env_kwargs, final_episodes)
    records(int(model.num_timesteps))
    return TrainResult(
        run_dir, model, int(model.num_timesteps), None if ckpt is None else ckpt[1], final
    )
