"""Residual RL on the analytic controllers: a learned correction added to an IBVS twist."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import EzPickle

from vsgym._checks import choice, finite_scalar
from vsgym.envs.policies import AnalyticPolicy
from vsgym.envs.servo_env import ServoEnv, constructor_arguments
from vsgym.envs.task import vertex_depth_errors
from vsgym.envs.wrappers import ResidualAction
from vsgym.errors import ErrorRanges, TrueSystemRanges
from vsgym.geometry import invert, transform_points

__all__ = [
    "ResidualServoEnv",
    "BASES",
    "DEPTH_DISTRIBUTIONS",
    "MIN_DEPTH_IMBALANCE",
    "unbalanced_depth_errors",
]

BASES: tuple[str, ...] = ("points", "sdelta", "it", "invariant", "none")
"""Base controllers of ``ResidualServoEnv``; "none" is pure RL on the same env."""

DEPTH_DISTRIBUTIONS: tuple[str, ...] = ("vertex", "uniform", "unbalanced")
"""How ``ResidualServoEnv`` draws its per-point depth errors (see its docstring)."""

MIN_DEPTH_IMBALANCE = 0.25
"""The least |sum_i Z*_i s_i| / sum_i Z*_i of an "unbalanced" draw's signs."""


def unbalanced_depth_errors(
    rng: np.random.Generator, depth_error: float, weights: np.ndarray
) -> np.ndarray:
    """Depth errors e s_i whose weighted sum is not near zero (``MIN_DEPTH_IMBALANCE``).

    e is uniform in [0, ``depth_error``] and s_i a random sign per point, the signs
    redrawn (from ``rng``) until |sum_i w_i s_i| / sum_i w_i >= ``MIN_DEPTH_IMBALANCE``.
    With w_i the nominal goal depths Z*_i, sum_i w_i e_i / sum_i w_i is the relative
    error of the mean nominal depth, the single Z of a constant-depth controller: on a
    zero-sum draw such as the square's (+1, -1, -1, +1) that mean is exact and the
    per-point errors cancel for it; here it is off by at least e / 4.

    Args:
        rng: the generator.
        depth_error: the largest |e_i|, in [0, 1).
        weights: (N,) positive weights (the nominal goal depths).
    """
    w = np.asarray(weights, dtype=float)
    e = rng.uniform(0.0, depth_error)
    while True:  # all signs equal always passes: P(accept) >= 2 / 2^N per draw
        signs = rng.choice((-1.0, 1.0), len(w))
        if abs(w @ signs) >= MIN_DEPTH_IMBALANCE * w.sum():
            return e * signs


class ResidualServoEnv(ResidualAction, EzPickle):
    """A ``ServoEnv`` whose action is a bounded correction of an analytic controller's twist.

    **Action** (``Box(-1, 1, (6,))``, 7 with ``zoom``): the correction ``a``; the servo env
    receives ``clip(a_base + residual_scale * a, -1, 1)``, with ``a_base`` the action of
    ``AnalyticPolicy(base)`` (IBVS with the episode's *nominal*, wrong, model; a unit
    action is the servo env's unit twist, in the camera frame). A zero action is exactly
    the base controller. ``base="none"`` makes ``a_base = 0``: pure RL on the same
    episodes. NaN or infinite actions raise ``ValueError``.

    **Observation** (``Box`` of 7N + 13 floats, 7N + 15 with zoom): the servo env's
    features (5N + 1: current and reference pixels scaled to [-1, 1], visibility, focal),
    the base action (6, or 7; zeros for "none"), the feature velocity (2N: change of the
    scaled pixels over the last step, per second, clipped to +-10) and the action that
    was applied at the last step (6, or 7). The base action next to the motion it
    produced is what lets a policy infer the model error. With ``error_gain`` > 0, also
    the feature error (2N: current minus reference scaled pixels, 0 for a lost point)
    times ``error_gain``, clipped to +-10: near the goal the error is a few hundredths,
    and amplified it lets a linear policy learn a strong feedback on it (the shipped
    residual model uses 50).

    **Errors**: by default wide enough to leave the analytic stability domain: focal
    errors uniform in +-``focal_error`` (60 %) and per-point depth errors of at most
    ``depth_error`` (40 %) per episode. ``depth_distribution`` "vertex" (default) draws
    them as e s, e uniform in [0, ``depth_error``] and s a random sign per point: the
    depth-distribution errors of the robustness module (Z_hat_i = Z_i (1 + e d_i) with
    max |d_i| = 1, whose worst direction is a vertex); "uniform" draws each point
    uniformly in +-``depth_error`` (``ServoEnv``'s own draw); "unbalanced" draws vertex
    errors whose signs, weighted by the nominal goal depths, do not sum to near zero
    (``unbalanced_depth_errors``: the mean nominal depth, a constant-depth controller's
    single Z, is off by at least a quarter of e, so no averaging cancels the errors).
    ``reset(options={"errors": ...})`` fixes them (see ``ServoEnv.reset``).

    **True system** (``true_system``, a ``ServoEnv`` argument): the true camera, target
    and mount drawn per episode (``vsgym.errors.TrueSystemRanges``); the nominal model
    the base controller gets is the documented one with the errors above.

    **Out of distribution**: ``error_scale`` multiplies every range (focal, pp, xi,
    depth and the true system's) to evaluate on a larger box than training's (a scaled
    relative range must stay below 1). ``ResidualServoEnv.error_box(**kwargs)`` gives an
    argument set's ranges without opening PyBullet.

    **Degenerate base**: where the base controller's twist is not finite (degenerate
    features, e.g. sdelta with two points on one ray), the base action is zero.

    **Reward, start, episode end, info**: the servo env's (its ``failure_penalty`` for a
    lost point or a joint limit); ``info`` also holds
    ``base_action`` (the base action for the next step, the one in the observation) and,
    after a step, ``applied_action`` (what the servo env received at that step).

    Args:
        base: a name of ``BASES``.
        depth_distribution: one of ``DEPTH_DISTRIBUTIONS``.
        residual_scale: bound of the correction, in unit actions (> 0).
        failure_penalty: what a lost point or a joint limit costs beyond the servo env's
            bound that makes quitting never pay (10 by default).
        error_gain: amplification of the feature error in the observation (0: left
            out of the observation).
        base_gain: lambda of the base controller, 1/s, or ViSP's adaptive gain as
            ``"L0:LINF[:SLOPE]"`` (``AnalyticPolicy``'s ``gain``).
        base_interaction, base_depth: the base controller's L_hat and depths
            (``AnalyticPolicy``'s ``interaction`` and ``depth``; default "current" and
            "estimated").
        error_scale: factor on every error range (> 0; 1: the ranges as given).
        camera, control, focal_error, depth_error: as in ``ServoEnv`` (defaults:
            "pinhole", "kinematic", 0.6, 0.4).
        **servo_kwargs: any other ``ServoEnv`` argument (``obs_mode`` must be "features").

    **Parts**: a ``gymnasium.Wrapper`` (``vsgym.envs.wrappers.ResidualAction``) of a
    ``ServoEnv`` built from these arguments: ``env.unwrapped`` is that servo env (its
    ``nominal_model``, ``n_points``), ``wrapper.layout`` the observation's layout.

    Version history: v0, first release (``error_scale``, ``true_system`` and the
    "unbalanced" depth draws added later, defaults unchanged).
    """

    def __init__(
        self,
        base: str = "points",
        *,
        depth_distribution: str = "vertex",
        residual_scale: float = 0.5,
        failure_penalty: float = 10.0,
        error_gain: float = 0.0,
        base_gain: float | str = 1.0,
        base_interaction: str = "current",
        base_depth: str = "estimated",
        camera: str = "pinhole",
        control: str = "kinematic",
        focal_error: float = 0.6,
        depth_error: float = 0.4,
        error_scale: float = 1.0,
        **servo_kwargs: Any,
    ) -> None:
        EzPickle.__init__(
            self,
            base,
            depth_distribution=depth_distribution,
            residual_scale=residual_scale,
            failure_penalty=failure_penalty,
            error_gain=error_gain,
            base_gain=base_gain,
            base_interaction=base_interaction,
            base_depth=base_depth,
            camera=camera,
            control=control,
            focal_error=focal_error,
            depth_error=depth_error,
            error_scale=error_scale,
            **servo_kwargs,
        )
        if base not in BASES:
            raise ValueError(f"base must be one of {', '.join(BASES)}; got {base!r}")
        if servo_kwargs.get("obs_mode", "features") != "features":
            raise ValueError(
                "obs_mode must be 'features' for the residual env, got "
                f"{servo_kwargs['obs_mode']!r}"
            )
        self.base = base
        self.depth_distribution = choice(
            "depth_distribution", depth_distribution, DEPTH_DISTRIBUTIONS
        )
        ranges, true_system = _scaled_ranges(focal_error, depth_error, error_scale, servo_kwargs)
        self.error_ranges, self.error_scale = ranges, float(error_scale)
        self.depth_error = ranges.depth
        if float(error_scale) != 1.0:  # else the arguments pass on exactly as given
            servo_kwargs = {**servo_kwargs, "pp_error": ranges.pp, "xi_error": ranges.xi}
            servo_kwargs["true_system"] = true_system
        self.failure_penalty = finite_scalar("failure_penalty", failure_penalty, nonneg=True)
        # checked before the servo env opens a PyBullet client
        finite_scalar("residual_scale", residual_scale, positive=True)
        finite_scalar("error_gain", error_gain, nonneg=True)
        self._error_rng: np.random.Generator | None = None
        servo = ServoEnv(
            camera,  # type: ignore[arg-type]
            control=control,  # type: ignore[arg-type]
            focal_error=ranges.focal,
            depth_error=ranges.depth if depth_distribution == "uniform" else 0.0,
            failure_penalty=failure_penalty,
            **servo_kwargs,
        )
        target = servo.task.target  # the nominal goal depths weigh "unbalanced" draws
        X_star = transform_points(invert(target.desired_pose), target.points)
        self._goal_depths = servo.camera0.depth(X_star)
        policy = (
            None
            if base == "none"
            else AnalyticPolicy(
                base, gain=base_gain, interaction=base_interaction, depth=base_depth
            )
        )
        super().__init__(servo, policy, residual_scale=residual_scale, error_gain=error_gain)

    @classmethod
    def parts(cls, *args: Any, **kwargs: Any):
        """The wrapped servo env's sensor configuration and task (see ``ServoEnv.parts``).

        Raises:
            TypeError: an argument the env does not take.
            ValueError: a bad value.
        """
        a = constructor_arguments(cls, args, kwargs)
        ranges, true_system = _scaled_ranges(
            a["focal_error"], a["depth_error"], a.pop("error_scale"), a
        )
        a.update(focal_error=ranges.focal, depth_error=ranges.depth, pp_error=ranges.pp)
        a.update(xi_error=ranges.xi, true_system=true_system)
        for own in (
            "base",
            "residual_scale",
            "error_gain",
            "base_gain",
            "base_interaction",
            "base_depth",
        ):
            a.pop(own)
        if a.pop("depth_distribution") != "uniform":
            a["depth_error"] = 0.0  # vertex draws come as fixed errors at reset
        return ServoEnv.parts(**a)

    @classmethod
    def error_box(cls, *args: Any, **kwargs: Any) -> tuple[ErrorRanges, TrueSystemRanges]:
        """The error ranges an env of these arguments draws from, ``error_scale`` applied.

        No PyBullet: for the training box of a study (``ErrorRanges.half_range``).

        Raises:
            TypeError, ValueError: bad arguments.
        """
        a = constructor_arguments(cls, args, kwargs)
        return _scaled_ranges(a["focal_error"], a["depth_error"], a["error_scale"], a)

    def base_action(self, servo_obs: np.ndarray) -> np.ndarray:
        """The base controller's action; zeros where its twist is not finite.

        A degenerate base (e.g. sdelta with two points on one ray, far from the goal)
        holds still instead of stopping the run: the episode goes on to its end (the
        correction may move the camera out of the degeneracy) and counts as a failure
        unless it succeeds.
        """
        try:
            return super().base_action(servo_obs)
        except ValueError as exc:
            if "non-finite twist" not in str(exc):  # AnalyticPolicy's degenerate features
                raise
            return np.zeros(self.action_space.shape, dtype=np.float32)

    @property
    def servo(self) -> ServoEnv:
        """The wrapped servo env."""
        return self.env.unwrapped

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset with this episode's depth errors (vertex draws), then as ``ResidualAction``.

        ``options`` as in ``ServoEnv.reset``; fixed ``errors`` replace the draws.
        """
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        if self.depth_distribution != "uniform":
            if seed is not None or self._error_rng is None:
                # a stream of its own: the servo env's, seeded alike, draws the start pose
                key = [int(np.random.default_rng().integers(2**31)) if seed is None else seed, 1]
                self._error_rng = np.random.default_rng(key)
            if self.depth_distribution == "vertex":
                depth = vertex_depth_errors(self._error_rng, self.depth_error, self.servo.n_points)
            else:
                depth = unbalanced_depth_errors(
                    self._error_rng, self.depth_error, self._goal_depths
                )
            errors = {"depth": depth, **dict((options or {}).get("errors", {}))}
            options = {**(options or {}), "errors": errors}
        return super().reset(seed=seed, options=options)


def _scaled_ranges(
    focal_error: Any, depth_error: Any, error_scale: Any, servo_kwargs: dict[str, Any]
) -> tuple[ErrorRanges, TrueSystemRanges]:
    """The nominal-error and true-system ranges of the arguments, times ``error_scale``."""
    ranges = ErrorRanges(
        focal=focal_error,
        pp=servo_kwargs.get("pp_error", 0.0),
        xi=servo_kwargs.get("xi_error", 0.0),
        depth=depth_error,
    )
    true_system = TrueSystemRanges.coerce(servo_kwargs.get("true_system"))
    if finite_scalar("error_scale", error_scale, positive=True) == 1.0:
        return ranges, true_system
    return ranges.scaled(error_scale), true_system.scaled(error_scale)
