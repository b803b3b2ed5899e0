"""The one registry of SB3 algorithms: name -> SB3 class, typed config class (trainable).

``vsgym train``, ``vsgym sweep``, ``vsgym evaluate --model`` and
``vsgym.training.compare`` look algorithms up here, by a case-insensitive name
(``--algo PPO`` is ``ppo``); run folders, configs and records always use the lower-case
name. Every entry can load and evaluate a model; the entries with a typed config
(``ALGOS``: PPO, SAC and sb3-contrib's TQC) can also be trained. Adding a trainable
algorithm is one entry here, its config dataclass in ``config.py`` and its
``hyperparams/<name>.yml``.

The algorithm of a model zip without a record (``algorithm_of_model``) is read from the
zip's ``data`` (SB3's JSON of the model's attributes, read as JSON, never unpickled): the
module of its ``policy_class`` names the algorithm, and where several algorithms share
a policy module (PPO, A2C and TRPO share ``ActorCriticPolicy``; TD3 and DDPG share
``TD3Policy``) the attributes only one of them saves (``markers``) tell them apart. A
DDPG zip reads as TD3, which is the same actor with the same ``predict``.
"""

from __future__ import annotations

import importlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Algorithm",
    "ALGORITHMS",
    "ALGOS",
    "get_algorithm",
    "algorithm_name",
    "trainable_algorithm",
    "algorithm_from_zip",
    "algorithm_of_model",
    "load_model",
    "normalization_file",
    "load_normalization",
]


@dataclass(frozen=True)
class Algorithm:
    """One algorithm of the registry.

    Attributes:
        name: the lower-case name (``ppo``): run folders, ``hyperparams/<name>.yml``.
        sb3_name: the class name in ``module`` (``PPO``).
        config_name: its hyperparameter dataclass in ``vsgym.training.config``, or None
            for an algorithm that is evaluated only (no typed config: not trainable here).
        module: the module holding the class (``stable_baselines3``, ``sb3_contrib``).
        off_policy: it has a replay buffer (checkpoints save it beside the model).
        markers: attributes its saved ``data`` has and the other algorithms of the same
            policy module lack (``algorithm_from_zip``).
    """

    name: str
    sb3_name: str
    config_name: str | None
    module: str = "stable_baselines3"
    off_policy: bool = False
    markers: tuple[str, ...] = ()

    @property
    def trainable(self) -> bool:
        """It has a typed config and a hyperparameter file: ``vsgym train`` trains it."""
        return self.config_name is not None

    @property
    def config_class(self) -> type:
        """The typed hyperparameter class (``PPOConfig``).

        Raises:
            ValueError: an algorithm without a typed config (evaluated only).
        """
        if self.config_name is None:
            raise _not_trainable(self.name)
        from vsgym.training import config

        return getattr(config, self.config_name)

    def sb3_class(self) -> type:
        """The SB3 model class (imports ``module`` now: torch and SB3 are heavy)."""
        return getattr(importlib.import_module(self.module), self.sb3_name)

    def policy_modules(self) -> set[str]:
        """The modules of the policy classes its models save (imports the class)."""
        return {cls.__module__ for cls in self.sb3_class().policy_aliases.values()}


ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm("ppo", "PPO", "PPOConfig", markers=("n_epochs", "clip_range")),
    "sac": Algorithm("sac", "SAC", "SACConfig", off_policy=True),
    "tqc": Algorithm("tqc", "TQC", "TQCConfig", module="sb3_contrib", off_policy=True),
    "a2c": Algorithm("a2c", "A2C", None),
    "td3": Algorithm("td3", "TD3", None, off_policy=True),
    "ddpg": Algorithm("ddpg", "DDPG", None, off_policy=True),
    "trpo": Algorithm("trpo", "TRPO", None, module="sb3_contrib", markers=("cg_max_steps",)),
    "ars": Algorithm("ars", "ARS", None, module="sb3_contrib"),
    "crossq": Algorithm("crossq", "CrossQ", None, module="sb3_contrib", off_policy=True),
}
"""Every algorithm whose models load and evaluate (continuous actions, no recurrence)."""

ALGOS: tuple[str, ...] = tuple(name for name, a in ALGORITHMS.items() if a.trainable)
"""The trainable algorithms: those with a typed config and a ``hyperparams/<name>.yml``."""


def _not_trainable(name: str) -> ValueError:
    return ValueError(
        f"algo {name!r} can be evaluated (vsgym evaluate --model) but not trained here: "
        f"trainable algorithms are {', '.join(ALGOS)} (any case)"
    )


def get_algorithm(name: str) -> Algorithm:
    """The registry entry of ``name`` (case-insensitive).

    Raises:
        ValueError: an unknown name, listing the known ones.
    """
    if not isinstance(name, str) or name.lower() not in ALGORITHMS:
        raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)} (any case), got {name!r}")
    return ALGORITHMS[name.lower()]


def algorithm_name(name: str) -> str:
    """The registry's lower-case name of ``name`` (``"PPO"`` -> ``"ppo"``)."""
    return get_algorithm(name).name


def trainable_algorithm(name: str) -> Algorithm:
    """The registry entry of a trainable ``name`` (case-insensitive).

    Raises:
        ValueError: an unknown name, or an algorithm that is evaluated only.
    """
    if isinstance(name, str) and name.lower() in ALGORITHMS and name.lower() not in ALGOS:
        raise _not_trainable(name.lower())
    if not isinstance(name, str) or name.lower() not in ALGOS:
        raise ValueError(f"algo must be one of {', '.join(ALGOS)} (any case), got {name!r}")
    return ALGORITHMS[name.lower()]


def algorithm_from_zip(path: str | os.PathLike) -> str:
    """The algorithm of an SB3 model zip, from the JSON ``data`` inside it.

    Raises:
        ValueError: not an SB3 zip (no readable ``data``), or a policy class of none of
            the registry's algorithms.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        module = data["policy_class"]["__module__"]
    except (zipfile.BadZipFile, KeyError, TypeError, ValueError, OSError) as exc:
        raise ValueError(
            f"{path} is not a stable-baselines3 model zip (no readable 'data' with a "
            f"policy_class): {type(exc).__name__}: {exc}"
        ) from None
    candidates = []
    for algo in ALGORITHMS.values():
        try:
            modules = algo.policy_modules()
        except ImportError:  # sb3-contrib not installed: its algorithms are out
            continue
        if module in modules and all(key in data for key in algo.markers):
            candidates.append(algo)
    if not candidates:
        raise ValueError(
            f"{path}: its policy class comes from {module!r}, which none of the algorithms "
            f"{', '.join(ALGORITHMS)} uses"
        )
    # the most specific: PPO (2 markers) before TRPO (1) before A2C (0); ties: the first
    return max(candidates, key=lambda a: len(a.markers)).name


def algorithm_of_model(path: str | os.PathLike) -> str:
    """The algorithm of a model zip: its record, its run folder, else the zip's data.

    In that order: ``algo`` of ``<model>.json`` beside the zip (the records of the
    shipped models and of ``vsgym train`` runs), ``algo`` of ``args.yml`` of the run
    folder it sits in, else ``algorithm_from_zip``.

    Raises:
        ValueError: a record naming an unknown algorithm, or a zip that tells none.
    """
    path = Path(path)
    record = path.with_suffix(".json")
    name = None
    if record.is_file():
        name = json.loads(record.read_text(encoding="utf-8")).get("algo")
    elif (path.parent / "args.yml").is_file():
        import yaml

        record = path.parent / "args.yml"
        args = yaml.safe_load(record.read_text(encoding="utf-8")) or {}
        name = args.get("algo") if isinstance(args, dict) else None
    if name is None:
        return algorithm_from_zip(path)
    try:
        return get_algorithm(name).name
    except ValueError as exc:
        raise ValueError(f"{record}, the record of {path.name}: {exc}") from None


def load_model(path: str | os.PathLike, env=None, algo: str | None = None):
    """Load an SB3 model zip on CPU with its algorithm (``algorithm_of_model`` unless given).

    Args:
        path: the zip.
        env: an env to attach (SB3 checks that its spaces are the model's).
        algo: the algorithm's name, when known.
    """
    name = algorithm_of_model(path) if algo is None else algo
    return get_algorithm(name).sb3_class().load(path, env=env, device="cpu")


def normalization_file(path: str | os.PathLike) -> Path:
    """The ``VecNormalize`` statistics saved beside a model zip: ``<stem>_vecnormalize.pkl``."""
    path = Path(path)
    return path.with_name(f"{path.stem}_vecnormalize.pkl")


def load_normalization(path: str | os.PathLike):
    """The observation normalization of a model zip, or None where it has none.

    The statistics stored in the zip (``vsgym.training.agents.NORMALIZATION_ENTRY``, JSON),
    else those of the ``VecNormalize`` file older runs saved beside it
    (``normalization_file``; a pickle, which runs code: trust its source).

    Returns:
        A ``vsgym.training.agents.ObservationNormalization``: ``normalize(obs)`` gives what
        the model was trained on.

    Raises:
        ValueError: malformed statistics in the zip.
    """
    import pickle

    from vsgym.training.agents import ObservationNormalization, embedded_normalization

    inside = embedded_normalization(path)
    if inside is not None:
        return inside
    stats = normalization_file(path)
    if not stats.is_file():
        return None
    with open(stats, "rb") as fh:
        norm = pickle.load(fh)  # the run's own file, as SB3's VecNormalize.load reads it
    return ObservationNormalization.of_vec_normalize(norm)
