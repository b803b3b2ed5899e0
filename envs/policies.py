"""Analytic controllers as policies of the servo environments.

A policy reads the env's observation (current pixels, visibility) and the episode's
*nominal* model (``env.unwrapped.nominal_model``: the wrong camera, depth estimates and
reference image), never the true one, and returns an action: the controller's twist
divided by the env's unit twist and clipped to [-1, 1]. Observations are read through the
env's ``ObservationLayout`` (``unpack``), never by index.

(Over 500 lines: every policy of the envs sits here beside the one name lookup,
``make_policy``, that the CLI, the studies and the tuning share.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsgym._checks import choice, finite_scalar, positive_int
from vsgym.cameras import ZoomLens
from vsgym.controllers import (
    FEATURE_SETS,
    IBVS,
    AdaptiveGain,
    as_gain,
    make_features,
)
from vsgym.controllers.broyden import BROYDEN_RATE, BroydenCorrection, model_interaction
from vsgym.controllers.variants import VARIANT_INTERACTIONS
from vsgym.envs.layout import pixels_from_scaled
from vsgym.envs.task import EpisodeModel
from vsgym.envs.zoom_control import (
    OBSERVATION_NAMES,
    ZoomObservation,
    decode_blob_diameter,
    decode_focal,
)

__all__ = [
    "AnalyticPolicy",
    "CONTROLLERS",
    "POLICY_DEPTH_MODES",
    "POLICY_INTERACTIONS",
    "FixedZoom",
    "HeuristicZoom",
    "MarginZoom",
    "ModelPolicy",
    "TordoffMurrayPolicy",
    "ZeroAction",
    "ZoomToFocal",
    "ZoomAgent",
    "ResidualZoomAgent",
    "ZOOM_POLICIES",
    "make_policy",
]

CONTROLLERS: tuple[str, ...] = tuple(FEATURE_SETS)
"""Names of the analytic controllers: one per feature set of ``vsgym.controllers``."""

POLICY_INTERACTIONS: tuple[str, ...] = VARIANT_INTERACTIONS
"""L_hat of an analytic policy: the controllers' modes, or "broyden" (current, corrected
on line from the motion it produced: ``vsgym.controllers.broyden``)."""
POLICY_DEPTH_MODES: tuple[str, ...] = ("estimated", "constant", "desired")
"""Depths an analytic policy may use in L_hat: all from the nominal model."""
SATURATIONS: tuple[str, ...] = ("clip", "scale")
"""How an analytic policy brings a twist beyond the unit action back (``AnalyticPolicy``)."""


class AnalyticPolicy:
    """IBVS with a named feature set, as a policy.

    Args:
        controller: a name of ``CONTROLLERS`` ("points", "sdelta", "it", ...).
        gain: lambda, 1/s (the twist is -lambda L^+ e in m/s and rad/s), or ViSP's adaptive
            gain (an ``AdaptiveGain``, or its text ``"L0:LINF[:SLOPE]"``).
        saturation: how a twist beyond the unit action is brought back: "clip" (each
            component clipped to [-1, 1], which turns the direction) or "scale" (the whole
            twist scaled down by its largest ratio, keeping the direction: ViSP's
            ``vpRobot::saturateVelocities``).
        interaction: "current", "desired" or "mean" (see ``vsgym.controllers.IBVS``), or
            "broyden": the current L_hat plus a correction learned on line from the
            feature change each step's twist produced (``vsgym.controllers.broyden``;
            not in zoom envs, whose focal changes move the features too).
        depth: the depths in L_hat, from the nominal model only: "estimated" (the nominal
            depths at the goal scaled by the apparent size), "constant" (their mean for
            every point: a single Z), or "desired" (the nominal depths at the goal).
        broyden_rate: the rate of the "broyden" correction, in (0, 1].

    In a zoom env, the focal rate comes from the heuristic zoom law
    (``vsgym.controllers.zoom.BorderSizeZoom``: zoom out near the border, keep the size
    in a band), and controllers whose features depend on the intrinsics see the pixels
    rescaled to the reference focal (the zoom encoder gives f / f0; pixels scale about
    the principal point with f); the invariant controller needs no such correction.

    Call ``reset(env)`` after each ``env.reset`` (it reads the new nominal model), then
    ``policy(obs)`` at every step. Where the env receives another action than the
    policy's (a residual env adds its correction), ``applied(action)`` tells the policy,
    for the "broyden" law's learning.
    """

    def __init__(
        self,
        controller: str,
        *,
        gain: float | str | AdaptiveGain = 1.0,
        interaction: str = "current",
        depth: str = "estimated",
        saturation: str = "clip",
        broyden_rate: float = BROYDEN_RATE,
    ) -> None:
        if controller not in FEATURE_SETS:
            raise ValueError(
                f"controller must be one of {', '.join(FEATURE_SETS)}; got {controller!r}"
            )
        self.name = controller
        self.gain = as_gain(gain)
        self.interaction = choice("interaction", interaction, POLICY_INTERACTIONS)
        self._broyden = BroydenCorrection(broyden_rate) if interaction == "broyden" else None
        # "true" would read the true depths: an oracle, not a policy
        self.depth = choice("depth", depth, POLICY_DEPTH_MODES)
        self.saturation = choice("saturation", saturation, SATURATIONS)
        self._ibvs: IBVS | None = None
        self._model: EpisodeModel | None = None

    def reset(self, env) -> None:
        """Build the controller from the env's nominal model of this episode."""
        servo = env.unwrapped
        model = servo.nominal_model
        if model is None:
            raise ValueError("reset the env before the policy: it has no nominal model yet")
        self._model = model
        self._layout = servo.layout
        feats = make_features(self.name, model.camera, model.target)
        self._zoom_law = None
        if model.zoom is not None:
            from vsgym.controllers.zoom import BorderSizeZoom

            cam = model.camera
            self._zoom_law = BorderSizeZoom(cam.width, cam.height, model.zoom)
        if self._broyden is not None:
            if model.zoom is not None:
                raise ValueError(
                    "the 'broyden' interaction does not run in a zoom env (its focal "
                    "changes move the features beside the twist); use 'current'"
                )
            self._broyden.reset()
        self._invariant = getattr(feats, "intrinsics_invariant", False)
        # depths: the nominal ones at the goal, scaled by the apparent size (no oracle)
        self._ibvs = IBVS(
            feats,
            model.uv_star,
            model.depth_star,
            gain=self.gain,
            interaction=model_interaction(self.interaction),
            depth=self.depth,
        )

    def twist(self, uv: np.ndarray) -> np.ndarray:
        """The controller's camera twist (6,) for current pixels (N, 2)."""
        if self._ibvs is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        if self._broyden is None:
            return self._ibvs.twist(uv)[0]
        e, L = self._ibvs.error_and_interaction(uv)
        return self._ibvs.law(e, self._broyden.jacobian(e, L), uv)

    def applied(self, action: np.ndarray) -> None:
        """The action the env received at this step, where it is not the policy's."""
        if self._broyden is not None:
            twist = np.asarray(action, dtype=float)[:6] * self._model.max_twist
            self._broyden.moved(twist * self._model.dt)

    def __call__(self, obs) -> np.ndarray:
        """Action for an observation of the env (features or dict mode).

        Raises:
            ValueError: called before ``reset(env)``, or the controller's twist is not
                finite (degenerate features; the message gives the pixels).
        """
        if self._ibvs is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        f = self._layout.unpack(obs)
        m = self._model
        uv = pixels_from_scaled(f["uv"], m.camera.width, m.camera.height)
        visible = f["visible"] > 0.5
        if not visible.all():  # a lost point: stop (the env ends the episode)
            return np.zeros(6 + (m.zoom is not None), dtype=np.float32)
        if m.zoom is None:
            v = self.twist(uv)
        else:
            lens = m.zoom
            focal = lens.f_min + (float(f["focal"]) + 1) / 2 * (lens.f_max - lens.f_min)
            p0 = np.array([m.camera.u0, m.camera.v0])
            v = self.twist(uv if self._invariant else p0 + (m.focal0 / focal) * (uv - p0))
        if not np.all(np.isfinite(v)):
            raise ValueError(
                f"the {self.name!r} controller gave a non-finite twist {v} for the pixels "
                f"{uv.tolist()}: its features are degenerate there"
            )
        action = v / m.max_twist
        if self.saturation == "scale":
            action = action / max(1.0, float(np.abs(action).max()))
        action = np.clip(action, -1.0, 1.0)
        if m.zoom is not None:
            new_focal = self._zoom_law(uv[None], np.array([focal]), m.dt)[0]
            rate = (new_focal - focal) / (m.dt * lens.max_rate)
            action = np.append(action, np.clip(rate, -1.0, 1.0))
        action = action.astype(np.float32)
        self.applied(action)  # the env's, unless a wrapper tells otherwise
        return action


class FixedZoom:
    """Fixed zoom on ``vsgym/ZoomControl-v0``: the lens stays at the env's ``initial_focal``.

    The focal itself is an env argument (``initial_focal``), so that a fixed-zoom
    baseline at f px is ``gym.make("vsgym/ZoomControl-v0", initial_focal=f)`` with this
    policy; the invariant controller in the env still positions the camera.
    """

    name = "fixed-zoom"

    def reset(self, env) -> None:
        """Nothing to prepare: the action is always zero."""

    def __call__(self, obs) -> np.ndarray:
        """Zero focal rate."""
        return np.zeros(1, dtype=np.float32)


class HeuristicZoom:
    """The heuristic zoom law (``BorderSizeZoom``) as a policy of ``vsgym/ZoomControl-v0``.

    It reads the env's last measurement (``env.unwrapped.last_measurement``: the detected
    pixels the controller servos on, no ground truth): zoom out near the border, keep the
    target's size in ``size_band``; while a point is lost, zoom out at the fastest rate.

    Args:
        size_band, margin, zoom_in_margin, gain: as for
            ``vsgym.controllers.zoom.BorderSizeZoom`` (its defaults).
    """

    name = "heuristic-zoom"

    def __init__(
        self,
        size_band: tuple[float, float] = (0.3, 0.5),
        margin: float = 0.05,
        zoom_in_margin: float = 0.2,
        gain: float = 0.5,
    ):
        self.size_band = tuple(size_band)
        self.margin = margin
        self.zoom_in_margin = zoom_in_margin
        self.gain = gain
        self._env = None

    def reset(self, env) -> None:
        """Build the law for the env's camera and lens."""
        from vsgym.controllers.zoom import BorderSizeZoom

        self._env = env.unwrapped
        cam = self._env.camera0
        self._law = BorderSizeZoom(
            cam.width,
            cam.height,
            cam.zoom,
            size_band=self.size_band,
            margin=self.margin,
            zoom_in_margin=self.zoom_in_margin,
            gain=self.gain,
        )

    def __call__(self, obs) -> np.ndarray:
        """Focal rate (fraction of the lens' fastest) towards the law's focal."""
        if self._env is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        env = self._env
        m, f, lens = env.last_measurement, env.camera.f, env.camera.zoom
        if not m.visible[: env.n_points].all():
            return np.array([-1.0], dtype=np.float32)
        uv = m.uv[: env.n_points][None]
        new_f = self._law(uv, np.array([f]), env.robot.dt)[0]
        rate = (new_f - f) / (env.robot.dt * lens.max_rate)
        return np.array([np.clip(rate, -1.0, 1.0)], dtype=np.float32)


def _zoom_observation(obs) -> dict[str, float]:
    """The named entries of a ``vsgym/ZoomControl-v0`` observation (its layout's unpack)."""
    values = np.asarray(obs).reshape(-1)
    if values.shape != (len(OBSERVATION_NAMES),):
        raise ValueError(
            f"a ZoomControl observation has {len(OBSERVATION_NAMES)} entries, got {values.shape}"
        )
    return {k: float(v) for k, v in ZoomObservation.layout.unpack(values).items()}


class MarginZoom:
    """A margin rule on ``vsgym/ZoomControl-v0`` that reads the observation only.

    Zoom out at the fastest rate while a point is lost or the smallest of the four border
    margins is below ``out_margin``; above ``in_margin``, zoom in at the rate
    ``gain * (margin - in_margin)`` (fractions of the lens' fastest, at most 1); in
    between, hold. Margins are fractions of the image size, as in the observation.

    Args:
        out_margin: margin below which the rule zooms out, in [0, 0.5).
        in_margin: margin above which it zooms in, in [out_margin, 0.5).
        gain: zoom-in rate per unit of margin, > 0.
    """

    name = "margin-zoom"

    def __init__(self, out_margin: float = 0.08, in_margin: float = 0.18, gain: float = 8.0):
        self.out_margin = finite_scalar("out_margin", out_margin, nonneg=True)
        self.in_margin = finite_scalar("in_margin", in_margin, nonneg=True)
        self.gain = finite_scalar("gain", gain, positive=True)
        if not self.out_margin <= self.in_margin < 0.5:
            raise ValueError(
                f"margins must satisfy 0 <= out_margin <= in_margin < 0.5, got "
                f"out_margin={out_margin}, in_margin={in_margin}"
            )

    def reset(self, env) -> None:
        """Nothing to prepare: the rule reads the observation only."""

    def __call__(self, obs) -> np.ndarray:
        """Focal rate (fraction of the lens' fastest) for the observation."""
        o = _zoom_observation(obs)
        margin = min(o["margin_left"], o["margin_right"], o["margin_top"], o["margin_bottom"])
        if o["visible_fraction"] < 1.0 or margin < self.out_margin:
            rate = -1.0
        elif margin > self.in_margin:
            rate = min(1.0, self.gain * (margin - self.in_margin))
        else:
            rate = 0.0
        return np.array([rate], dtype=np.float32)


class ZoomToFocal:
    """Fixed zoom, fairly started: from the env's start focal zoom to ``focal``, then hold.

    The lens starts at the env's ``initial_focal`` (its widest by default, where every
    point is in view), moves to ``focal`` at up to the lens' fastest rate and stays
    there. It reads the focal from the observation (the lens encoder); the lens' range,
    rate and the step come from the env's configuration at ``reset``.

    Args:
        focal: the focal to hold, px (clipped to the lens' range).
    """

    name = "zoom-to"

    def __init__(self, focal: float = 1200.0) -> None:
        self.focal = finite_scalar("focal", focal, positive=True)
        self._lens = None

    def reset(self, env) -> None:
        """Read the lens and the control step of the env."""
        env = env.unwrapped
        self._lens, self._dt = env.camera0.zoom, env.robot.dt

    def __call__(self, obs) -> np.ndarray:
        """The focal rate towards ``focal``."""
        if self._lens is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        lens = self._lens
        f = decode_focal(_zoom_observation(obs)["focal"], lens)
        goal = min(max(self.focal, lens.f_min), lens.f_max)
        rate = (goal - f) / (self._dt * lens.max_rate)
        return np.array([np.clip(rate, -1.0, 1.0)], dtype=np.float32)


class TordoffMurrayPolicy:
    """Tordoff & Murray's reactive zoom (``TordoffMurrayZoom``) on ``vsgym/ZoomControl-v0``.

    It reads the observation only: the four border margins and the apparent disc
    diameter give the bounding box of the detected discs, the visible fraction says
    whether a point is lost, the focal is the lens encoder; the image size, principal
    point, lens and step come from the env's configuration at ``reset``, which also
    clears the Kalman filter.

    Args:
        **law: ``TordoffMurrayZoom`` parameters (``alpha``, ``process_noise``,
            ``pixel_noise``, ``fast_time``, ``slow_time``, ``border``, ``zoom_in_gain``).
    """

    name = "tordoff-murray"

    def __init__(self, **law) -> None:
        from vsgym.controllers.zoom import TordoffMurrayZoom

        # validated now: a bad parameter fails before any episode
        TordoffMurrayZoom(2, 2, ZoomLens(1.0, 2.0), **law)
        self.law_kwargs = law
        self._law = None

    def reset(self, env) -> None:
        """Build the law for the env's camera and lens; forget the tracked target."""
        from vsgym.controllers.zoom import TordoffMurrayZoom

        env = env.unwrapped
        cam = env.camera0
        self._size = np.array([cam.width, cam.height], dtype=float)
        self._lens, self._dt = cam.zoom, env.robot.dt
        self._law = TordoffMurrayZoom(
            cam.width, cam.height, cam.zoom, center=(cam.u0, cam.v0), **self.law_kwargs
        )

    def __call__(self, obs) -> np.ndarray:
        """Focal rate (fraction of the lens' fastest) for the observation."""
        if self._law is None:
            raise ValueError("call policy.reset(env) after env.reset()")
        o = _zoom_observation(obs)
        lens = self._lens
        f = decode_focal(o["focal"], lens)
        # the box of the discs, not of their centres: out by the mean blob radius
        radius = decode_blob_diameter(o["blob_diameter"]) / 2
        lo = np.array([o["margin_left"], o["margin_top"]]) * self._size - radius
        hi = (1 - np.array([o["margin_right"], o["margin_bottom"]])) * self._size + radius
        box = np.stack([lo, hi]) if o["visible_fraction"] >= 1.0 else np.full((2, 2), np.nan)
        new_f = self._law(box[None], np.array([f]), self._dt)[0]
        rate = (new_f - f) / (self._dt * lens.max_rate)
        return np.array([np.clip(rate, -1.0, 1.0)], dtype=np.float32)


MODELS_DIR = Path(__file__).parent / "models"
ZOOM_AGENT_MODEL = MODELS_DIR / "zoom_agent.zip"
"""The shipped zoom agent (PPO); ``models/zoom_agent.json`` records how it was trained."""


class ModelPolicy:
    """A trained SB3 (or sb3-contrib) model as a policy of an env.

    Any model of ``vsgym.training.algorithms.ALGORITHMS`` (PPO, SAC, TQC, A2C, TD3, DDPG,
    TRPO, ARS, CrossQ). The algorithm is the one its record names (``algo`` in
    ``<model>.json`` beside the zip, as the shipped models and ``vsgym train`` runs have,
    or in ``args.yml`` of its run folder), else the one the zip's saved data tells
    (``vsgym.training.algorithms.algorithm_of_model``). A model trained with
    ``normalize: true`` sees its observations normalized with the statistics stored in
    its zip (``vsgym.training.agents``; older runs: ``<zip stem>_vecnormalize.pkl``).

    Args:
        model: path of an SB3 model zip.
        deterministic: use the mean action (the evaluation convention).
        threads: torch threads of this process, set when the model loads (default 1: one
            observation at a time gains nothing from more, and in evaluation workers on a
            busy machine they wait on each other: a CNN ran 30x slower); None leaves
            torch's setting.

    Raises:
        FileNotFoundError: ``model`` does not exist.
    """

    name = "model"

    def __init__(
        self, model: str | Path, *, deterministic: bool = True, threads: int | None = 1
    ) -> None:
        path = Path(model)
        if not path.is_file():
            kind = "" if self.name == "model" else f"{self.name} "
            raise FileNotFoundError(f"no {kind}model file at {path}")
        self.path = path
        self.deterministic = deterministic
        self.threads = None if threads is None else positive_int("threads", threads)
        self._model = None
        self._norm = None

    @property
    def algorithm(self) -> str:
        """The algorithm's lower-case name (record, run folder, else the zip's data).

        Raises:
            ValueError: a zip that is no SB3 model of a known algorithm.
        """
        # the registry lives with training; a model needs the [train] extra anyway
        from vsgym.training.algorithms import algorithm_of_model

        return algorithm_of_model(self.path)

    @property
    def model(self):
        """The SB3 model, loaded on first use (so that the policy pickles to workers)."""
        if self._model is None:
            from vsgym.training.algorithms import load_model, load_normalization

            if self.threads is not None:
                import torch

                torch.set_num_threads(self.threads)
            self._norm = load_normalization(self.path)  # VecNormalize statistics, if any
            self._model = load_model(self.path, algo=self.algorithm)
        return self._model

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_model": None, "_norm": None}

    def reset(self, env) -> None:
        """Check that the model fits the env's spaces (observations and actions)."""
        for what in ("observation", "action"):
            mine = getattr(self.model, f"{what}_space").shape
            theirs = getattr(env, f"{what}_space").shape
            if what == "observation" and len(theirs) == 3 and mine == (theirs[2], *theirs[:2]):
                continue  # an image model sees (C, H, W): SB3's predict transposes (H, W, C)
            if mine != theirs:
                spec = getattr(env, "spec", None)
                env_name = f"the env {spec.id}" if spec is not None else "the env"
                raise ValueError(
                    f"the model {self.path} expects {what}s of shape {mine}, {env_name} "
                    f"gives {theirs}{self._record_hint()}"
                )

    def _record_hint(self) -> str:
        """Where its record names the env id the model runs on, that id."""
        record = self.path.with_suffix(".json")
        if record.is_file():
            import json

            meta = json.loads(record.read_text(encoding="utf-8"))
            env_id = meta.get("env_id") or meta.get("env")
            if env_id:
                return f" (its record {record.name} names the env {env_id})"
        return ""

    def __call__(self, obs) -> np.ndarray:
        """The model's action for ``obs`` (normalized as in training, where it was)."""
        model = self.model
        if self._norm is not None:
            obs = self._norm.normalize(obs)
        action, _ = model.predict(obs, deterministic=self.deterministic)
        return np.asarray(action, dtype=np.float32)


class ZoomAgent(ModelPolicy):
    """A trained SB3 zoom agent as a policy of ``vsgym/ZoomControl-v0``.

    Args:
        model: path of an SB3 model zip (any algorithm of ``ModelPolicy``); default the
            shipped agent.
        deterministic: use the mean action (the evaluation convention).

    Raises:
        FileNotFoundError: ``model`` does not exist.
    """

    name = "zoom-agent"

    def __init__(self, model: str | Path | None = None, *, deterministic: bool = True) -> None:
        super().__init__(ZOOM_AGENT_MODEL if model is None else model, deterministic=deterministic)


class ResidualZoomAgent(ModelPolicy):
    """A model trained on a residual zoom env, as a policy of the zoom env itself.

    The model was trained on ``vsgym/ZoomTrackResidual-v0`` (``ZoomResidualEnv``): its
    action corrects a zoom rule's focal rate. This policy computes the rule on the zoom
    env (``vsgym/ZoomTrack-v0``, or any zoom env), gives the model the residual env's
    observation (the zoom observation and the rule's rate) and returns the rate the
    residual env would apply (``ZoomRuleResidual``, shared with the env), so that it
    runs beside the rules on the same env and seeds (``vsgym study zoom``). The rule,
    its parameters and ``residual_scale`` come from the model's record
    (``ZoomRuleResidual.of_model``).

    Args:
        model: path of the SB3 model zip (any algorithm of ``ModelPolicy``).
        deterministic: use the mean action (the evaluation convention).

    Raises:
        FileNotFoundError: ``model`` does not exist.
        ValueError: a model without a record of a residual zoom env.
    """

    name = "residual-zoom"

    def __init__(self, model: str | Path, *, deterministic: bool = True) -> None:
        from vsgym.envs.zoom_residual import ZoomRuleResidual

        super().__init__(model, deterministic=deterministic)
        self.residual = ZoomRuleResidual.of_model(self.path)

    def reset(self, env) -> None:
        """Reset the rule on the env; check that the model fits its residual spaces."""
        zoom = env.unwrapped
        self._layouts = (zoom.layout, zoom.layout.extended(("base_action", (1,))))
        self.residual.reset(env)
        mine = (self.model.observation_space.shape, self.model.action_space.shape)
        if mine != ((self._layouts[1].size,), (1,)):
            raise ValueError(
                f"the model {self.path} expects observations and actions of shapes {mine}, "
                f"a residual zoom env on {zoom.__class__.__name__} gives "
                f"{((self._layouts[1].size,), (1,))}{self._record_hint()}"
            )

    def __call__(self, obs) -> np.ndarray:
        """The rule's focal rate corrected by the model (what the residual env applies)."""
        from vsgym.envs.zoom_residual import observation_with_rule

        base = self.residual.rule_action(obs)
        action = super().__call__(observation_with_rule(*self._layouts, obs, base))
        return self.residual.applied(base, action)


class ZeroAction:
    """The zero action: a residual env's base alone (controller, or zoom rule)."""

    name = "zero"

    def reset(self, env) -> None:
        """Read the action shape."""
        self._shape = env.action_space.shape

    def __call__(self, obs) -> np.ndarray:
        """Zeros of the action's shape."""
        return np.zeros(self._shape, dtype=np.float32)


ZOOM_POLICIES: tuple[str, ...] = (
    "fixed-zoom",
    "zoom-to",
    "heuristic-zoom",
    "margin-zoom",
    "tordoff-murray",
    "zoom-agent",
    "residual-zoom",
)
"""Policies of ``vsgym/ZoomControl-v0`` (the env's invariant controller positions);
"residual-zoom" runs a model trained on ``vsgym/ZoomTrackResidual-v0``."""


def _same_entry_point(env_id: str, family: str) -> bool:
    """``env_id`` is ``family`` or a variant of it (``vsgym.envs.MODEL_ENV_IDS``)."""
    from gymnasium.envs.registration import registry

    spec = registry.get(env_id)
    return spec is not None and spec.entry_point == registry[family].entry_point


def make_policy(
    name: str,
    env_id: str,
    *,
    gain: float | AdaptiveGain = 1.0,
    model: str | Path | None = None,
    interaction: str = "current",
    depth: str = "estimated",
    policy_kwargs: dict | None = None,
):
    """The policy ``name`` for env ``env_id``: an analytic controller or a zoom policy.

    Args:
        name: a name of ``CONTROLLERS`` or ``ZOOM_POLICIES``, "model" (the SB3 zip
            ``model`` on any env) or "zero" (the residual env's base controller alone).
        env_id: the env it drives.
        gain: the analytic controller's lambda, 1/s, or an ``AdaptiveGain``.
        interaction: its L_hat (``POLICY_INTERACTIONS``: "current", "desired", "mean",
            "broyden").
        depth: its depths (``POLICY_DEPTH_MODES``).
        model: the zip of "model", "zoom-agent" or "residual-zoom".
        policy_kwargs: the zoom policy's parameters (e.g. ``{"focal": 1200}`` for
            "zoom-to", ``{"size_band": (0.6, 0.7)}`` for "heuristic-zoom"), or an analytic
            controller's ``saturation``.

    Raises:
        ValueError: an unknown name, or a policy that does not drive that env.
    """
    zoom_env = _same_entry_point(env_id, "vsgym/ZoomControl-v0")  # or a variant of it
    kwargs = dict(policy_kwargs or {})
    if name == "model":
        if model is None:
            raise ValueError("controller 'model' needs a model zip (--model PATH)")
        return ModelPolicy(model, **kwargs)
    if name == "zero":
        residual_ids = ("vsgym/ResidualServo-v0", "vsgym/ZoomTrackResidual-v0")
        if not any(_same_entry_point(env_id, family) for family in residual_ids):
            raise ValueError(
                f"controller 'zero' is for the residual envs ({', '.join(residual_ids)} and "
                f"their variants), not {env_id}"
            )
        return ZeroAction()
    if name in ZOOM_POLICIES:
        if not zoom_env:
            raise ValueError(f"controller {name!r} drives vsgym/ZoomControl-v0 only, not {env_id}")
        classes = {
            "fixed-zoom": FixedZoom,
            "zoom-to": ZoomToFocal,
            "heuristic-zoom": HeuristicZoom,
            "margin-zoom": MarginZoom,
            "tordoff-murray": TordoffMurrayPolicy,
        }
        if name == "zoom-agent":
            return ZoomAgent(model, **kwargs)
        if name == "residual-zoom":
            if model is None:
                raise ValueError(
                    "residual-zoom needs the zip of a model trained on a residual zoom env "
                    "(--model PATH, e.g. of vsgym/ZoomTrackResidual-v0)"
                )
            return ResidualZoomAgent(model, **kwargs)
        try:
            return classes[name](**kwargs)
        except TypeError as exc:
            raise ValueError(f"bad policy arguments for {name!r}: {exc}") from None
    if zoom_env:
        raise ValueError(
            f"vsgym/ZoomControl-v0 takes a zoom policy ({', '.join(ZOOM_POLICIES)}), got {name!r}"
        )
    if model is not None:
        raise ValueError(f"--model is for 'model' and zoom-agent, not for {name!r}")
    if _same_entry_point(env_id, "vsgym/ResidualServo-v0"):
        raise ValueError(
            f"{env_id} takes a correction: controller 'zero' (its base alone) "
            f"or 'model', not {name!r}"
        )
    unknown = sorted(set(kwargs) - {"saturation"})
    if unknown:
        raise ValueError(
            f"an analytic controller takes only saturation=clip|scale as a policy argument, "
            f"got {unknown} for {name!r}"
        )
    return AnalyticPolicy(name, gain=gain, interaction=interaction, depth=depth, **kwargs)
