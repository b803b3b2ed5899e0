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

__all__ = ["ResidualServoEnv", "BASES"]

BASES: tuple[str, ...] = ("points", "sdelta", "it", "invariant", "none")
"""Base controllers of ``ResidualServoEnv``; "none" is pure RL on the same env."""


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
    uniformly in +-``depth_error`` (``ServoEnv``'s own draw). ``reset(options={"errors":
    ...})`` fixes them (see ``ServoEnv.reset``).

    **Reward, start, episode end, info**: the servo env's (its ``failure_penalty`` for a
    lost point or a joint limit); ``info`` also holds
    ``base_action`` (the base action for the next step, the one in the observation) and,
    after a step, ``applied_action`` (what the servo env received at that step).

    Args:
        base: a name of ``BASES``.
        depth_distribution: "vertex" or "uniform".
        residual_scale: bound of the correction, in unit actions (> 0).
        failure_penalty: what a lost point or a joint limit costs beyond the servo env's
            bound that makes quitting never pay (10 by default).
        error_gain: amplification of the feature error in the observation (0: left
            out of the observation).
        base_gain: lambda of the base controller, 1/s.
        base_interaction, base_depth: the base controller's L_hat and depths
            (``AnalyticPolicy``'s ``interaction`` and ``depth``; default "current" and
            "estimated").
        camera, control, focal_error, depth_error: as in ``ServoEnv`` (defaults:
            "pinhole", "kinematic", 0.6, 0.4).
        **servo_kwargs: any other ``ServoEnv`` argument (``obs_mode`` must be "features").

    **Parts**: a ``gymnasium.Wrapper`` (``vsgym.envs.wrappers.ResidualAction``) of a
    ``ServoEnv`` built from these arguments: ``env.unwrapped`` is that servo env (its
    ``nominal_model``, ``n_points``), ``wrapper.layout`` the observation's layout.

    Version history: v0, first release.
    """

    def __init__(
        self,
        base: str = "points",
        *,
        depth_distribution: str = "vertex",
        residual_scale: float = 0.5,
        failure_penalty: float = 10.0,
        error_gain: float = 0.0,
        base_gain: float = 1.0,
        base_interaction: str = "current",
        base_depth: str = "estimated",
        camera: str = "pinhole",
        control: str = "kinematic",
        focal_error: float = 0.6,
        depth_error: float = 0.4,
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
            "depth_distribution", depth_distribution, ("vertex", "uniform")
        )
        self.depth_error = finite_scalar("depth_error", depth_error, nonneg=True)
        self.failure_penalty = finite_scalar("failure_penalty", failure_penalty, nonneg=True)
        # checked before the servo env opens a PyBullet client
        finite_scalar("residual_scale", residual_scale, positive=True)
        finite_scalar("error_gain", error_gain, nonneg=True)
        self._error_rng: np.random.Generator | None = None
        servo = ServoEnv(
            camera,  # type: ignore[arg-type]
            control=control,  # type: ignore[arg-type]
            focal_error=focal_error,
            depth_error=depth_error if depth_distribution == "uniform" else 0.0,
            failure_penalty=failure_penalty,
            **servo_kwargs,
        )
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
        if self.depth_distribution == "vertex":
            if seed is not None or self._error_rng is None:
                # a stream of its own: the servo env's, seeded alike, draws the start pose
                key = [int(np.random.default_rng().integers(2**31)) if seed is None else seed, 1]
                self._error_rng = np.random.default_rng(key)
            depth = vertex_depth_errors(self._error_rng, self.depth_error, self.servo.n_points)
            errors = {"depth": depth, **dict((options or {}).get("errors", {}))}
            options = {**(options or {}), "errors": errors}
        return super().reset(seed=seed, options=options)
