"""Typed hyperparameters from ``hyperparams/<algo>.yml`` (the rl-baselines3-zoo layout).

Each file maps env ids to hyperparameters, with a ``default:`` entry that applies to every
env; an env's entry overrides the default key by key. Files are read with
``yaml.safe_load`` and every value is checked against its field: unknown keys raise
``ValueError`` naming them, and nothing is ever ``eval``-ed. Learning-rate and clip-range
schedules are written ``lin_<initial>``; activation functions by name (``ACTIVATIONS``).

A file holds hyperparameters only, never env settings: an ``env_kwargs`` entry is refused,
so that ``vsgym train --env X`` trains exactly ``gym.make(X)`` plus the ``--env-kwargs``
typed on the command line (an env a model needs is a registered id of its own, see
``vsgym.envs.MODEL_ENV_IDS``). The shipped files are also valid for rl-baselines3-zoo
(``python -m rl_zoo3.train -conf training/hyperparams/ppo.yml``): every env entry is
complete on its own (it merges ``default:`` with YAML's ``<<: *default``, which
``yaml.safe_load`` resolves, so both tools read the same values), and ``activation_fn`` is
left at SB3's default, since rl-zoo3 hands a policy_kwargs mapping to SB3 unchanged.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from vsgym.training.algorithms import ALGOS, get_algorithm, trainable_algorithm

__all__ = [
    "ALGOS",
    "ACTIVATIONS",
    "PolicyConfig",
    "PPOConfig",
    "SACConfig",
    "TQCConfig",
    "LinearSchedule",
    "load_hyperparams",
    "make_config",
    "hyperparams_file",
    "config_to_dict",
    "model_kwargs",
    "apply_overrides",
]

Algo = Literal["ppo", "sac", "tqc"]
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")
_LIN = re.compile(r"^lin_([0-9.eE+-]+)$")


@dataclass(frozen=True)
class LinearSchedule:
    """A learning rate (or clip range) decreasing linearly from ``initial`` to 0.

    SB3 calls it with the remaining progress, 1 at the start of training and 0 at the end.
    """

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        """The rate at ``progress_remaining`` (1 at the start, 0 at the end)."""
        return progress_remaining * self.initial


def _kind(kind: str, default: Any = None, factory: Any = None, algos: tuple[str, ...] = ()):
    meta = {"kind": kind, "algos": algos}  # algos: the only algorithms it belongs to
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class PolicyConfig:
    """``policy_kwargs``: network sizes, activation by name, initial log std.

    Attributes:
        net_arch: hidden layer sizes shared by actor and critic, or a mapping of
            ``pi``/``vf`` (PPO) or ``pi``/``qf`` (SAC, TQC) to sizes.
        activation_fn: a name of ``ACTIVATIONS``.
        log_std_init: initial log standard deviation of the Gaussian policy.
        ortho_init: orthogonal initialisation (PPO only).
        n_critics: number of Q networks (SAC and TQC only).
        n_quantiles: quantiles of each TQC critic (TQC only).
    """

    net_arch: Any = _kind("net_arch")
    activation_fn: str | None = _kind("activation", None)
    log_std_init: float | None = _kind("float?", None)
    ortho_init: bool | None = _kind("bool?", None, algos=("ppo",))
    n_critics: int | None = _kind("int+?", None, algos=("sac", "tqc"))
    n_quantiles: int | None = _kind("int+?", None, algos=("tqc",))

    def to_sb3(self) -> dict[str, Any]:
        """The ``policy_kwargs`` of an SB3 model (torch activation classes)."""
        from torch import nn

        classes = {
            "tanh": nn.Tanh,
            "relu": nn.ReLU,
            "elu": nn.ELU,
            "leaky_relu": nn.LeakyReLU,
            "gelu": nn.GELU,
            "silu": nn.SiLU,
        }
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if f.name == "activation_fn":
                value = classes[value]
            elif f.name == "net_arch":
                value = (
                    {k: list(v) for k, v in value.items()}
                    if isinstance(value, Mapping)
                    else list(value)
                )
            out[f.name] = value
        return out


@dataclass(frozen=True)
class _Common:
    """The hyperparameters of every algorithm.

    ``normalize`` (rl-zoo3's key) wraps the training envs in SB3's ``VecNormalize``
    (observations and rewards, with the algorithm's ``gamma``); the observation statistics
    are stored in every model zip (``vsgym.training.agents``; the whole ``VecNormalize``
    beside it as ``<zip stem>_vecnormalize.pkl`` for ``--resume``), and the model's
    evaluations, ``ModelPolicy`` and ``load_agent`` normalize observations with them. A
    mapping (rl-zoo3's form) sets ``VecNormalize``'s ``norm_obs``, ``norm_reward`` and
    ``epsilon``. The feature servo recipe uses ``{epsilon: 1.0e-4}``: the reference pixels
    are constant in training, and with the default 1e-8 a sub-pixel detector bias at test
    time becomes a 1e4x input shift (0/100 successes on detected features); 1e-4 caps the
    scale at 100x.
    """

    n_timesteps: int = _kind("int+", 100_000)
    n_envs: int = _kind("int+", 1)
    policy: str = _kind("policy", "MlpPolicy")
    normalize: bool | dict[str, bool] = _kind("normalize", False)
    env_kwargs: dict[str, Any] = _kind("mapping", factory=dict)
    learning_rate: float | str = _kind("schedule", 3e-4)
    batch_size: int = _kind("int+", 64)
    gamma: float = _kind("float", 0.99)
    use_sde: bool = _kind("bool", False)
    sde_sample_freq: int = _kind("int", -1)
    policy_kwargs: PolicyConfig = _kind("policy_kwargs", factory=PolicyConfig)


@dataclass(frozen=True)
class PPOConfig(_Common):
    """PPO hyperparameters (the names of ``stable_baselines3.PPO``'s arguments)."""

    n_steps: int = _kind("int+", 2048)
    n_epochs: int = _kind("int+", 10)
    gae_lambda: float = _kind("float", 0.95)
    clip_range: float | str = _kind("schedule", 0.2)
    normalize_advantage: bool = _kind("bool", True)
    ent_coef: float = _kind("float", 0.0)
    vf_coef: float = _kind("float", 0.5)
    max_grad_norm: float = _kind("float", 0.5)
    target_kl: float | None = _kind("float?", None)


@dataclass(frozen=True)
class SACConfig(_Common):
    """SAC hyperparameters (the names of ``stable_baselines3.SAC``'s arguments)."""

    batch_size: int = _kind("int+", 256)
    buffer_size: int = _kind("int+", 100_000)
    learning_starts: int = _kind("int", 100)
    tau: float = _kind("float", 0.005)
    train_freq: int = _kind("int+", 1)
    gradient_steps: int = _kind("int", 1)
    ent_coef: float | str = _kind("auto", "auto")
    target_update_interval: int = _kind("int+", 1)
    target_entropy: float | str = _kind("auto", "auto")
    use_sde_at_warmup: bool = _kind("bool", False)


@dataclass(frozen=True)
class TQCConfig(SACConfig):
    """TQC hyperparameters (sb3-contrib's ``TQC``: SAC with truncated quantile critics)."""

    top_quantiles_to_drop_per_net: int = _kind("int", 2)


_NOT_MODEL_ARGS = ("n_timesteps", "n_envs", "policy", "normalize", "env_kwargs", "policy_kwargs")


def _bad(where: str, key: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"{where}: {key} must be {allowed}, got {value!r}")


def _check(where: str, key: str, kind: str, value: Any, algo: str) -> Any:
    """Validate one value of a config against its kind; return the stored form."""
    is_int = isinstance(value, int) and not isinstance(value, bool)
    is_num = is_int or isinstance(value, float)
    if kind.endswith("?"):
        if value is None:
            return None
        kind = kind[:-1]
    if kind in ("int", "int+"):
        if not is_int or (kind == "int+" and value <= 0):
            raise _bad(where, key, value, "a positive integer" if kind == "int+" else "an integer")
        return value
    if kind == "float":
        if not is_num:
            raise _bad(where, key, value, "a number")
        return float(value)
    if kind == "normalize":
        if isinstance(value, Mapping):
            kinds = {"norm_obs": bool, "norm_reward": bool, "epsilon": float}
            if set(value) - set(kinds) or not all(
                isinstance(v, kinds[k]) and not (kinds[k] is float and v <= 0)
                for k, v in value.items()
            ):
                raise _bad(
                    where, key, value,
                    "true, false or {norm_obs: BOOL, norm_reward: BOOL, epsilon: FLOAT > 0}",
                )  # fmt: skip
            return dict(value)
        kind = "bool"
    if kind == "bool":
        if isinstance(value, str) and value.lower() in ("true", "false"):
            value = value.lower() == "true"  # YAML's spelling, typed on a command line
        if not isinstance(value, bool):
            raise _bad(where, key, value, "true or false")
        return value
    if kind == "schedule":
        if is_num and value > 0:
            return float(value)
        match = _LIN.match(value) if isinstance(value, str) else None
        try:
            if match and float(match.group(1)) > 0:
                return value
        except ValueError:
            pass
        raise _bad(where, key, value, "a positive number or 'lin_<initial>'")
    if kind == "auto":
        if is_num or (isinstance(value, str) and re.match(r"^auto(_[0-9.eE+-]+)?$", value)):
            return float(value) if is_num else value
        raise _bad(where, key, value, "a number, 'auto' or 'auto_<initial>'")
    if kind == "policy":
        if value not in ("MlpPolicy", "MultiInputPolicy", "CnnPolicy"):
            raise _bad(where, key, value, "MlpPolicy, MultiInputPolicy or CnnPolicy")
        return value
    if kind == "mapping":
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise _bad(where, key, value, "a mapping of names to values")
        return dict(value)
    if kind == "activation":
        if value not in ACTIVATIONS:
            raise _bad(where, key, value, f"one of {', '.join(ACTIVATIONS)}")
        return value
    if kind == "net_arch":
        return _check_net_arch(where, value, algo)
    if kind == "policy_kwargs":
        return _build(PolicyConfig, value, f"{where}: policy_kwargs", algo)
    raise AssertionError(kind)  # pragma: no cover


def _check_net_arch(where: str, value: Any, algo: str) -> Any:
    def sizes(v: Any) -> tuple[int, ...]:
        if not isinstance(v, (list, tuple)) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in v
        ):
            raise _bad(where, "net_arch", value, "a list of positive layer sizes")
        return tuple(v)

    if value is None:
        return None
    if isinstance(value, Mapping):
        allowed = {"pi", "qf"} if get_algorithm(algo).off_policy else {"pi", "vf"}
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise ValueError(
                f"{where}: net_arch keys {unknown} unknown for {algo}; allowed {sorted(allowed)}"
            )
        return {k: sizes(v) for k, v in value.items()}
    return sizes(value)


def _build(cls: type, values: Any, where: str, algo: str) -> Any:
    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise ValueError(f"{where} must be a mapping of hyperparameters, got {values!r}")
    fields = {  # less the arguments of other algorithms' policies
        f.name: f
        for f in dataclasses.fields(cls)
        if not f.metadata["algos"] or algo in f.metadata["algos"]
    }
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(
            f"{where}: unknown hyperparameters {', '.join(map(str, unknown))} for {algo}; "
            f"allowed: {', '.join(sorted(fields))}"
        )
    kwargs = {k: _check(where, k, fields[k].metadata["kind"], v, algo) for k, v in values.items()}
    return cls(**kwargs)


def make_config(algo: str, values: Mapping[str, Any], where: str = "hyperparameters"):
    """Build the typed config of ``algo`` from a mapping (one entry of a yml file).

    Raises:
        ValueError: an unknown algorithm, an unknown key or a value of the wrong type.
    """
    entry = trainable_algorithm(algo)
    return _build(entry.config_class, values, where, entry.name)


def hyperparams_file(algo: str) -> Path:
    """The packaged ``hyperparams/<algo>.yml``."""
    name = trainable_algorithm(algo).name
    return Path(str(resources.files("vsgym.training") / "hyperparams" / f"{name}.yml"))


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None):
    """The merged config of ``env_id``: the file's ``default:`` entry, then the env's.

    Args:
        algo: a name of ``ALGOS`` ("ppo", "sac", "tqc").
        env_id: a registered env id; an id without an entry gets the default.
        path: a yml file in the same layout (default: the packaged ``<algo>.yml``).

    Raises:
        ValueError: a file that is not a mapping of entries, an entry for an unregistered
            env id, an ``env_kwargs`` entry (env settings are the env id's and the
            command line's, never a hyperparameter file's), an unknown key or a bad value.
    """
    import yaml

    path = Path(path) if path is not None else hyperparams_file(algo)
    if path.is_dir():
        raise ValueError(f"hyperparameter file {str(path)!r} is a folder, not a yml file")
    if not path.is_file():
        raise ValueError(f"hyperparameter file {str(path)!r} does not exist")
    with open(path, encoding="utf-8") as fh:
        try:
            data = yaml.safe_load(fh) or {}
        except yaml.YAMLError as exc:  # one line: the file, the line, the problem
            mark = getattr(exc, "problem_mark", None)
            where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = " ".join((getattr(exc, "problem", None) or str(exc)).split())
            raise ValueError(f"{path}:{where}: not valid YAML: {problem}") from None
    if not isinstance(data, Mapping) or not all(isinstance(v, Mapping) for v in data.values()):
        raise ValueError(f"{path}: expected a mapping of env ids (and 'default') to mappings")
    import gymnasium

    import vsgym.envs  # noqa: F401  (registers the ids)

    unknown = sorted(str(k) for k in data if k != "default" and k not in gymnasium.registry)
    if unknown:  # a misspelt id would silently leave its env on the defaults
        raise ValueError(f"{path}: entries for unregistered env ids: {', '.join(unknown)}")
    hidden = sorted(str(k) for k, v in data.items() if "env_kwargs" in v)
    if hidden:  # the env trained would not be gym.make(env_id)
        raise ValueError(
            f"{path}: env_kwargs in the entries {', '.join(hidden)}: a hyperparameter file "
            "does not change the env; register an id with those arguments "
            "(vsgym.envs) or type them with --env-kwargs"
        )
    merged = dict(data.get("default", {}))
    merged.update(data.get(env_id, {}))
    return make_config(algo, merged, where=f"{path.name} [{env_id}]")


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain YAML-safe dict of a config (tuples as lists, unset policy arguments left out)."""

    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    out = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if isinstance(v, PolicyConfig):
            v = {k: x for k, x in dataclasses.asdict(v).items() if x is not None}
        out[f.name] = plain(v)
    return out


def model_kwargs(config: Any) -> dict[str, Any]:
    """Keyword arguments of the SB3 model constructor (schedules and classes resolved)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        if f.name in _NOT_MODEL_ARGS:
            continue
        v = getattr(config, f.name)
        if f.metadata.get("kind") == "schedule" and isinstance(v, str):
            v = LinearSchedule(float(_LIN.match(v).group(1)))
        out[f.name] = v
    out["policy_kwargs"] = config.policy_kwargs.to_sb3()
    return out


def apply_overrides(config: Any, algo: str, overrides: Mapping[str, Any]) -> Any:
    """``config`` with some hyperparameters replaced, checked like a file's entry.

    Args:
        config: a typed config (``PPOConfig``, ``SACConfig``).
        algo: its algorithm.
        overrides: names of hyperparameters to values; a dotted name
            (``policy_kwargs.net_arch``, ``env_kwargs.difficulty``) sets one entry of a
            nested mapping.

    Raises:
        ValueError: an unknown name or a value of the wrong type, naming it.
    """
    values = config_to_dict(config)
    for key, value in overrides.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"hyperparameter names must be non-empty strings, got {key!r}")
        head, _, rest = key.partition(".")
        if not rest:
            values[head] = value
            continue
        if not isinstance(values.get(head), Mapping):
            raise ValueError(
                f"{key!r}: {head!r} is not a mapping of the {algo} config; dotted names "
                "go into policy_kwargs or env_kwargs"
            )
        values[head] = {**values[head], rest: value}
    return make_config(algo, values, where="overrides")
