"""Trained models as agents: one call loads a model with what it was trained with.

``load_agent(name_or_path)`` takes a shipped model's short name (``shipped_agents()``:
``pinhole-ppo``, ``zoom-agent``, ...) or the path of any SB3 model zip, and returns an
``Agent`` whose ``predict(obs)`` normalizes the observation as in training and returns
the deterministic action, so a model runs on ``gym.make(agent.env_id)`` without glue::

    import gymnasium as gym
    from vsgym.training import load_agent

    agent = load_agent("pinhole-ppo")
    env = gym.make(agent.env_id)
    obs, info = env.reset(seed=20000)
    obs, reward, terminated, truncated, info = env.step(agent.predict(obs))

The observation statistics of a model trained with ``normalize`` live inside its zip
(``NORMALIZATION_ENTRY``, JSON: the means, variances, epsilon and clip of SB3's
``VecNormalize``), where SB3's own loader ignores them; a zip without that entry falls
back to the ``<stem>_vecnormalize.pkl`` that older runs wrote beside it. SB3 cannot fold
the statistics into the policy itself: ``VecNormalize`` clips the normalized observation,
which no affine layer reproduces.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Agent",
    "NORMALIZATION_ENTRY",
    "ObservationNormalization",
    "load_agent",
    "model_path",
    "shipped_agents",
]

NORMALIZATION_ENTRY = "vsgym_normalization.json"
"""The zip entry holding a model's observation statistics (JSON)."""

_PACKAGE = Path(__file__).resolve().parent
_MODEL_FOLDERS = (_PACKAGE / "models", _PACKAGE.parent / "envs" / "models")


def shipped_agents() -> dict[str, Path]:
    """The shipped models by short name: each zip of the model folders that has a record.

    The name is the zip's stem with ``_`` as ``-`` (``envs/models/zoom_agent.zip`` is
    ``zoom-agent``); ``<name>.json`` beside it records its env id, command and evaluation.
    """
    found: dict[str, Path] = {}
    for folder in _MODEL_FOLDERS:
        for zip_path in sorted(folder.glob("*.zip")):
            if zip_path.with_suffix(".json").is_file():
                found[zip_path.stem.replace("_", "-")] = zip_path
    return found


def model_path(name_or_path: str | os.PathLike) -> Path:
    """The zip of a shipped model's short name, or the path given if it is a file.

    Raises:
        FileNotFoundError: neither a file nor a shipped name (the message lists the names).
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = shipped_agents()
    if str(name_or_path) in shipped:
        return shipped[str(name_or_path)]
    raise FileNotFoundError(
        f"no model file {str(name_or_path)!r} and no shipped model of that name; shipped: "
        f"{', '.join(shipped)}"
    )


@dataclass(frozen=True)
class ObservationNormalization:
    """SB3's ``VecNormalize`` observation transform, as plain arrays (no pickle).

    ``normalize(obs) = clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`` as float32,
    the operations of ``VecNormalize.normalize_obs`` (its bits). For a ``Dict``
    observation ``mean`` and ``var`` are dicts: the keys they hold are normalized, the
    others passed through, as ``norm_obs_keys`` does.
    """

    mean: Any
    var: Any
    epsilon: float
    clip: float

    def _one(self, x: Any, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        out = np.clip((x - mean) / np.sqrt(var + self.epsilon), -self.clip, self.clip)
        return out.astype(np.float32)

    def normalize(self, obs: Any) -> Any:
        """The normalized observation (float32 arrays)."""
        if isinstance(self.mean, dict):
            out = dict(obs)
            for key, mean in self.mean.items():
                out[key] = self._one(obs[key], mean, self.var[key])
            return out
        return self._one(obs, self.mean, self.var)

    def to_json(self) -> dict[str, Any]:
        """The JSON form stored in a model zip."""

        def lists(x: Any) -> Any:
            return {k: v.tolist() for k, v in x.items()} if isinstance(x, dict) else x.tolist()

        return {"mean": lists(self.mean), "var": lists(self.var), "epsilon": self.epsilon,
                "clip": self.clip}  # fmt: skip

    @classmethod
    def from_json(cls, doc: Any, where: str) -> ObservationNormalization:
        """Read the JSON form, checked (shapes, finite values, non-negative variances).

        Raises:
            ValueError: a malformed entry (``where`` names it).
        """
        try:
            epsilon, clip = float(doc["epsilon"]), float(doc["clip"])
            if isinstance(doc["mean"], dict):
                mean = {k: np.asarray(v, dtype=float) for k, v in doc["mean"].items()}
                var = {k: np.asarray(doc["var"][k], dtype=float) for k in mean}
            else:
                mean, var = np.asarray(doc["mean"], float), np.asarray(doc["var"], float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: not a normalization record ({exc!r})") from None
        pairs = [(mean[k], var[k]) for k in mean] if isinstance(mean, dict) else [(mean, var)]
        ok = epsilon >= 0 and clip > 0 and all(
            m.shape == v.shape and np.all(np.isfinite(m)) and np.all(np.isfinite(v))
            and np.all(v >= 0)
            for m, v in pairs
        )  # fmt: skip
        if not ok:
            raise ValueError(f"{where}: bad normalization statistics")
        return cls(mean, var, epsilon, clip)

    @classmethod
    def of_vec_normalize(cls, norm: Any) -> ObservationNormalization | None:
        """The transform of an SB3 ``VecNormalize`` (None where it does not normalize)."""
        if not norm.norm_obs:
            return None
        rms = norm.obs_rms
        if isinstance(rms, dict):
            keys = norm.norm_obs_keys or list(rms)
            mean = {k: np.array(rms[k].mean, dtype=float) for k in keys}
            var = {k: np.array(rms[k].var, dtype=float) for k in keys}
        else:
            mean, var = np.array(rms.mean, dtype=float), np.array(rms.var, dtype=float)
        return cls(mean, var, float(norm.epsilon), float(norm.clip_obs))


def embed_normalization(zip_path: str | os.PathLike, norm: ObservationNormalization) -> None:
    """Add (or replace) the normalization entry of a model zip, in place."""
    zip_path = Path(zip_path)
    with zipfile.ZipFile(zip_path) as archive:
        entries = {n: archive.read(n) for n in archive.namelist() if n != NORMALIZATION_ENTRY}
    entries[NORMALIZATION_ENTRY] = json.dumps(norm.to_json()).encode()
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            archive.writestr(name, data)


def embedded_normalization(zip_path: str | os.PathLike) -> ObservationNormalization | None:
    """The normalization stored in a model zip, or None where it has none (or no such file).

    Raises:
        ValueError: the file is no zip, or its entry is malformed.
    """
    zip_path = Path(zip_path)
    if not zip_path.is_file():
        return None
    try:
        with zipfile.ZipFile(zip_path) as archive:
            if NORMALIZATION_ENTRY not in archive.namelist():
                return None
            doc = json.loads(archive.read(NORMALIZATION_ENTRY))
    except (zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise ValueError(f"{zip_path}: {exc}") from None
    return ObservationNormalization.from_json(doc, f"{zip_path}:{NORMALIZATION_ENTRY}")


class Agent:
    """A trained model with its observation normalization: ``predict(obs)`` acts.

    Attributes:
        path: the model zip.
        algo: its algorithm's lower-case name.
        env_id: the env id its record names (None without a record).
        record: the record (``<zip>.json``), or {}.
        normalization: the observation transform, or None.
    """

    def __init__(self, path: Path, *, deterministic: bool = True) -> None:
        from vsgym.training.algorithms import algorithm_of_model, load_model, load_normalization

        self.path = path
        self.algo = algorithm_of_model(path)
        record = path.with_suffix(".json")
        self.record: dict[str, Any] = (
            json.loads(record.read_text(encoding="utf-8")) if record.is_file() else {}
        )
        self.env_id: str | None = self.record.get("env_id")
        self.deterministic = deterministic
        self.normalization = load_normalization(path)
        self.model = load_model(path, algo=self.algo)

    def predict(self, obs: Any) -> np.ndarray:
        """The model's action for one observation, normalized as in training."""
        if self.normalization is not None:
            obs = self.normalization.normalize(obs)
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.asarray(action, dtype=np.float32)

    def __call__(self, obs: Any) -> np.ndarray:
        """``predict(obs)``: an agent is a policy of ``vsgym.envs.evaluation.run_episode``."""
        return self.predict(obs)

    def __repr__(self) -> str:
        return f"Agent({str(self.path)!r}, algo={self.algo!r}, env_id={self.env_id!r})"


def load_agent(name_or_path: str | os.PathLike, *, deterministic: bool = True) -> Agent:
    """A shipped model by short name (``shipped_agents``) or any SB3 zip, ready to act.

    Args:
        name_or_path: a short name such as ``"pinhole-ppo"``, or a path to a model zip.
        deterministic: the mean action (the evaluation convention).

    Raises:
        FileNotFoundError: no such file or shipped name.
        ValueError: a zip that is no model of a known algorithm, or bad statistics.
    """
    return Agent(model_path(name_or_path), deterministic=deterministic)
