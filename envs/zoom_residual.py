"""Residual zoom control: a learned correction of a tuned zoom rule's focal rate.

The tuned rules beat the first learned zoom agent on ``vsgym/ZoomTrack-v0``; a residual
agent starts from the best of them instead of from scratch: its zero action is the rule.
``ZoomRuleResidual`` is the rule and the correction, shared by the env
(``ZoomResidualEnv``, ``vsgym/ZoomTrackResidual-v0``) and by the policy that runs a
residual model on the zoom env itself (``vsgym.envs.policies.ResidualZoomAgent``, the
``residual-zoom`` row of ``vsgym study zoom``), so that both apply the same focal rate.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from vsgym._checks import finite_scalar
from vsgym.envs.policies import make_policy
from vsgym.envs.wrappers import residual_applied
from vsgym.envs.zoom_control import ZoomControlEnv

__all__ = [
    "BASE_RULES",
    "ZOOM_TRACK_RULES",
    "ZoomResidualEnv",
    "ZoomRuleResidual",
    "best_tuned_rule",
    "tuned_rule_params",
]

BASE_RULES: tuple[str, ...] = ("heuristic-zoom", "margin-zoom", "tordoff-murray", "zoom-to")
"""The zoom rules a residual zoom agent may correct (``vsgym.envs.policies`` names)."""

ZOOM_TRACK_RULES = Path(__file__).parent / "models" / "zoom_track_rules.json"
"""The rules tuned on ``vsgym/ZoomTrack-v0`` (``vsgym study zoom --tune``)."""


def _tuned_rules(path: str | Path) -> dict[str, Any]:
    """The ``rules`` of a tuned-rules file, each with its ``params`` and ``best`` scores."""
    try:
        rules = json.loads(Path(path).read_text(encoding="utf-8"))["rules"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a `vsgym study zoom --tune` file ({exc!r})") from None
    for name, rule in rules.items():
        if not isinstance(rule.get("params"), dict) or "success_rate" not in rule.get("best", {}):
            raise ValueError(f"{path}: rule {name!r} has no params or best success_rate")
    return rules


def best_tuned_rule(path: str | Path = ZOOM_TRACK_RULES) -> tuple[str, dict[str, Any]]:
    """The best rule of a tuned-rules file and its parameters.

    The rule whose best candidate has the highest success rate on the tuning episodes,
    ties broken by the lower median final translation error (``vsgym.envs.tuning``'s
    own criterion). On the shipped ``ZOOM_TRACK_RULES`` both tuned rules succeed on all
    their tuning episodes and "heuristic-zoom" wins on the error (5.87 mm against 6.52 mm
    for "margin-zoom").

    Raises:
        ValueError: a file that is not a ``vsgym study zoom --tune`` output.
    """
    rules = _tuned_rules(path)
    known = {n: r for n, r in rules.items() if n in BASE_RULES}
    if not known:
        raise ValueError(f"{path}: no rule among {', '.join(BASE_RULES)}")
    name = max(
        known,
        key=lambda n: (
            known[n]["best"]["success_rate"],
            -known[n]["best"].get("median_translation_error_mm", float("inf")),
        ),
    )
    return name, dict(known[name]["params"])


def tuned_rule_params(name: str, path: str | Path = ZOOM_TRACK_RULES) -> dict[str, Any]:
    """The tuned parameters of rule ``name`` in a tuned-rules file ({} if not tuned there)."""
    rules = _tuned_rules(path)
    return dict(rules[name]["params"]) if name in rules else {}


class ZoomRuleResidual:
    """A zoom rule and the bounded correction of its focal rate.

    The focal rate applied is ``clip(rule_rate + residual_scale * clip(a, -1, 1), -1, 1)``
    (fractions of the lens' fastest rate); a zero correction applies the rule's rate bit
    for bit.

    Args:
        base_rule: a name of ``BASE_RULES``; None: the best rule of ``ZOOM_TRACK_RULES``
            (``best_tuned_rule``).
        rule_params: the rule's arguments; None: its tuned parameters in
            ``ZOOM_TRACK_RULES`` (the rule's defaults if it is not tuned there).
        residual_scale: bound of the correction, in unit actions (> 0).

    Raises:
        ValueError: an unknown rule, bad rule parameters or a scale that is not > 0.
    """

    def __init__(
        self,
        base_rule: str | None = None,
        *,
        rule_params: dict[str, Any] | None = None,
        residual_scale: float = 0.5,
    ) -> None:
        if base_rule is None:
            base_rule, tuned = best_tuned_rule()
        elif base_rule not in BASE_RULES:
            raise ValueError(f"base_rule must be one of {', '.join(BASE_RULES)}; got {base_rule!r}")
        else:
            tuned = tuned_rule_params(base_rule)
        if rule_params is not None and not isinstance(rule_params, dict):
            raise ValueError(f"rule_params must be a dict or None, got {rule_params!r}")
        self.base_rule = base_rule
        self.rule_params = dict(tuned if rule_params is None else rule_params)
        self.residual_scale = finite_scalar("residual_scale", residual_scale, positive=True)
        self.rule = make_policy(base_rule, "vsgym/ZoomControl-v0", policy_kwargs=self.rule_params)

    @classmethod
    def of_model(cls, model: str | Path) -> ZoomRuleResidual:
        """The rule and correction a model zip was trained with, from its records.

        The env id and ``env_kwargs`` come from ``<model>.json`` beside the zip (the
        records of ``vsgym train`` runs and of the shipped models), else from the run
        folder's ``args.yml`` (``env``) and ``config.yml`` (``env_kwargs``); the id's
        registered arguments come first, the recorded ones over them.

        Raises:
            ValueError: no record, or a model not trained on a residual zoom env.
        """
        from gymnasium.envs.registration import registry

        env_id, env_kwargs = _recorded_env(Path(model))
        spec = registry.get(env_id) if isinstance(env_id, str) else None
        entry = f"{__name__}:{ZoomResidualEnv.__name__}"
        if spec is None or spec.entry_point != entry:
            raise ValueError(
                f"the model {str(model)!r} was trained on {env_id!r}, not on a residual zoom "
                f"env ({entry}, e.g. vsgym/ZoomTrackResidual-v0)"
            )
        a = {**spec.kwargs, **env_kwargs}
        return cls(
            a.get("base_rule"),
            rule_params=a.get("rule_params"),
            residual_scale=a.get("residual_scale", 0.5),
        )

    def reset(self, env: gym.Env) -> None:
        """Reset the rule on the zoom env of this episode (after ``env.reset``)."""
        self.rule.reset(env)

    def rule_action(self, obs: np.ndarray) -> np.ndarray:
        """The rule's focal rate (1,) for a zoom-env observation, float32."""
        return np.asarray(self.rule(obs), dtype=np.float32).reshape(1)

    def applied(self, rule_action: np.ndarray, action) -> np.ndarray:
        """The focal rate (1,) applied for a correction ``action``.

        Raises:
            ValueError: an action not of shape (1,), or NaN or infinite.
        """
        return residual_applied(action, rule_action, self.residual_scale)


class ZoomResidualEnv(gym.Wrapper, EzPickle):
    """A zoom env whose action is a bounded correction of a tuned zoom rule's focal rate.

    The residual agent of the zoom while tracking (``vsgym/ZoomTrackResidual-v0``): the
    tuned rules beat the first learned agent there, so the learner starts from the best
    of them. The invariant controller positions, as in ``ZoomControlEnv``.

    **Action** (``Box(-1, 1, (1,))``): the correction ``a``; the zoom env receives the
    focal rate ``clip(rule_rate + residual_scale * a, -1, 1)`` (a fraction of the lens'
    fastest rate), with ``rule_rate`` the action of the rule ``base_rule`` on the zoom
    env's observation (and, for "heuristic-zoom", its last detection: never ground
    truth). A zero action is the rule, bit for bit. NaN or infinite actions raise
    ``ValueError``.

    **Base rule**: by default the best rule tuned on ``vsgym/ZoomTrack-v0``
    (``vsgym.envs.zoom_residual.ZOOM_TRACK_RULES``, chosen by ``best_tuned_rule``: the
    highest tuning success rate, ties by the lower median final translation error):
    "heuristic-zoom" (the border-and-size law, band 0.690-0.690, margin 0.089, zoom-in
    margin 0.095, gain 3.88), at 100 % of its tuning episodes and 5.87 mm against the
    margin rule's 100 % and 6.52 mm. ``rule_params`` replaces the tuned parameters.

    **Observation** (``Box`` of 13 floats): the zoom env's 12 (``OBSERVATION_NAMES``:
    margins, spread, visible fraction, focal, servo error, disc size, time, last zoom
    rate, which is the rate applied) followed by ``base_action``, the rule's focal rate
    for the next step: what the base does, next to what the policy sees.

    **Reward, start, episode end, success**: the zoom env's (``ZoomControlEnv``); ``info``
    also holds ``base_action`` (the rule's rate for the next step, the one in the
    observation) and, after a step, ``applied_action`` (the rate the zoom env received).

    Args:
        base_rule: a name of ``BASE_RULES``, or None for the best tuned rule.
        rule_params: the rule's arguments (None: its tuned ones).
        residual_scale: bound of the correction, in unit actions (> 0; default 0.5).
        **zoom_kwargs: any ``ZoomControlEnv`` argument (``vsgym/ZoomTrackResidual-v0``
            registers those of ``vsgym/ZoomTrack-v0``).

    **Parts**: a ``gymnasium.Wrapper`` of a ``ZoomControlEnv`` built from ``zoom_kwargs``
    (``env.unwrapped``) and a ``ZoomRuleResidual`` (``env.residual``: the rule and the
    correction); ``env.layout`` is the observation's layout.

    Version history: v0, first release.
    """

    def __init__(
        self,
        base_rule: str | None = None,
        *,
        rule_params: dict[str, Any] | None = None,
        residual_scale: float = 0.5,
        **zoom_kwargs: Any,
    ) -> None:
        EzPickle.__init__(
            self, base_rule, rule_params=rule_params, residual_scale=residual_scale, **zoom_kwargs
        )
        # checked before the zoom env opens a PyBullet client
        self.residual = ZoomRuleResidual(
            base_rule, rule_params=rule_params, residual_scale=residual_scale
        )
        super().__init__(ZoomControlEnv(**zoom_kwargs))
        zoom = self.env.unwrapped
        self._zoom_layout = zoom.layout
        self.layout = zoom.layout.extended(("base_action", (1,)))
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = self.layout.space()
        self._base_action = np.zeros(1, dtype=np.float32)

    @classmethod
    def parts(
        cls,
        base_rule: str | None = None,
        *,
        rule_params: dict[str, Any] | None = None,
        residual_scale: float = 0.5,
        **zoom_kwargs: Any,
    ):
        """The zoom env's sensor configuration and task (``ZoomControlEnv.parts``).

        Raises:
            TypeError: an argument the env does not take.
            ValueError: a bad value.
        """
        ZoomRuleResidual(base_rule, rule_params=rule_params, residual_scale=residual_scale)
        return ZoomControlEnv.parts(**zoom_kwargs)

    def _observation(self, zoom_obs: np.ndarray) -> np.ndarray:
        self._base_action = self.residual.rule_action(zoom_obs)
        return observation_with_rule(self._zoom_layout, self.layout, zoom_obs, self._base_action)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset the zoom env (``options`` as in ``ServoEnv.reset``), then the rule."""
        zoom_obs, info = self.env.reset(seed=seed, options=options)
        self.residual.reset(self.env)
        obs = self._observation(zoom_obs)
        return obs, {**info, "base_action": self._base_action.copy()}

    def step(self, action):
        """Apply the rule's focal rate plus ``residual_scale`` times the correction."""
        applied = self.residual.applied(self._base_action, action)
        zoom_obs, reward, term, trunc, info = self.env.step(applied)
        obs = self._observation(zoom_obs)
        extra = {"base_action": self._base_action.copy(), "applied_action": applied.copy()}
        return obs, reward, term, trunc, {**info, **extra}


def observation_with_rule(zoom_layout, layout, zoom_obs: np.ndarray, rule_action) -> np.ndarray:
    """The residual zoom observation: the zoom env's followed by the rule's action."""
    return layout.pack(**zoom_layout.unpack(zoom_obs), base_action=rule_action)


def _recorded_env(model: Path) -> tuple[Any, dict[str, Any]]:
    """(env id, env_kwargs) a model was trained on: its record, else its run folder."""
    import yaml

    record = model.with_suffix(".json")
    if record.is_file():
        meta = json.loads(record.read_text(encoding="utf-8"))
        return meta.get("env_id"), dict(meta.get("env_kwargs") or {})
    args, config = model.parent / "args.yml", model.parent / "config.yml"
    if args.is_file():
        env_id = (yaml.safe_load(args.read_text(encoding="utf-8")) or {}).get("env")
        meta = yaml.safe_load(config.read_text(encoding="utf-8")) if config.is_file() else {}
        return env_id, dict((meta or {}).get("env_kwargs") or {})
    raise ValueError(f"no {record.name} nor args.yml next to {str(model)!r}: its env is unknown")
