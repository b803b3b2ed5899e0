"""Gymnasium wrappers of the servo envs.

``ResidualAction``: the action becomes a bounded correction of a base policy's action
(an analytic controller), and the observation gains what a residual policy needs to infer
the model error: the base action, the feature velocity, the last applied action and,
optionally, the amplified feature error. Its fields extend the servo env's
``ObservationLayout`` (``wrapper.layout.unpack(obs)``).

``ResizeImage``: the camera image of an "image" or "dict" observation resized (e.g. to
84x84 for a ``CnnPolicy``), the rendered image itself unchanged.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vsgym._checks import finite_scalar
from vsgym.envs.layout import resized_image

__all__ = ["ResidualAction", "ResizeImage", "residual_applied"]


def residual_applied(action, base: np.ndarray, residual_scale: float) -> np.ndarray:
    """``clip(base + residual_scale * clip(action, -1, 1), -1, 1)`` as float32.

    A zero action gives ``base`` itself, bit for bit (no arithmetic on it).

    Args:
        action: the correction, of ``base``'s shape.
        base: the base policy's action (float32).
        residual_scale: bound of the correction, in unit actions.

    Raises:
        ValueError: an action of another shape, or with NaN or infinite values.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != base.shape:
        raise ValueError(f"action must have shape {base.shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or infinite values: {a}")
    if not np.any(a):
        return np.asarray(base, dtype=np.float32)  # bit for bit the base action
    applied = np.clip(base + residual_scale * np.clip(a, -1.0, 1.0), -1.0, 1.0)
    return np.asarray(applied, dtype=np.float32)


class ResidualAction(gym.Wrapper):
    """A servo env whose action is ``clip(a_base + residual_scale * a, -1, 1)``.

    A zero action applies the base action bit for bit. The base policy follows the
    ``AnalyticPolicy`` protocol (``reset(env)`` after each reset, ``policy(obs)`` per
    step, on the servo env's observation; ``applied(action)``, where it has one, is told
    what the servo env received); None gives ``a_base = 0`` (pure RL).

    **Observation**: the servo env's features, ``base_action`` (the base action for the
    next step), ``feature_velocity`` (change of the scaled pixels over the last step, per
    second, clipped to +-10; 0 for a point lost at either end), ``applied_action`` (what
    the servo env received at the last step) and, with ``error_gain`` > 0,
    ``feature_error`` (current minus reference scaled pixels, 0 for a lost point, times
    ``error_gain``, clipped to +-10). ``info`` adds ``base_action`` and, after a step,
    ``applied_action``.

    Args:
        env: a servo env with ``obs_mode="features"`` (a ``ServoEnv``).
        policy: the base policy, or None.
        residual_scale: bound of the correction, in unit actions (> 0).
        error_gain: amplification of the feature error (0: left out of the observation).

    Raises:
        ValueError: a bad scale or gain.
    """

    def __init__(
        self, env: gym.Env, policy=None, *, residual_scale: float = 0.5, error_gain: float = 0.0
    ) -> None:
        super().__init__(env)
        self.residual_scale = finite_scalar("residual_scale", residual_scale, positive=True)
        self.error_gain = finite_scalar("error_gain", error_gain, nonneg=True)
        self._policy = policy
        # a base that learns from the motion (the "broyden" law) is told the applied action
        self._tell_applied = getattr(policy, "applied", None)
        servo = env.unwrapped
        n, act = servo.n_points, env.action_space
        self._servo_layout = servo.layout
        fields = [
            ("base_action", act.shape),
            ("feature_velocity", (n, 2)),
            ("applied_action", act.shape),
        ]
        if self.error_gain:
            fields.append(("feature_error", (n, 2)))
        self.layout = servo.layout.extended(*fields)
        self.action_space = spaces.Box(-1.0, 1.0, act.shape, dtype=np.float32)
        self.observation_space = self.layout.space()
        self._zero = np.zeros(act.shape, dtype=np.float32)
        self._base_action = self._zero
        self._applied = self._zero
        self._features: np.ndarray | None = None

    def base_action(self, servo_obs: np.ndarray) -> np.ndarray:
        """The base policy's action for a servo-env observation (zeros without one)."""
        if self._policy is None:
            return self._zero.copy()
        return np.asarray(self._policy(servo_obs), dtype=np.float32)

    def _observation(self, servo_obs: np.ndarray) -> np.ndarray:
        now = self._servo_layout.unpack(servo_obs)
        before = self._servo_layout.unpack(self._features)
        uv = now["uv"].ravel()
        # a lost point has no motion: 0, as its scaled position is
        moving = np.repeat(now["visible"] > 0.5, 2) & np.repeat(before["visible"] > 0.5, 2)
        dt = self.env.unwrapped.robot.dt
        velocity = np.where(moving, (uv - before["uv"].ravel()) / dt, 0.0)
        self._features = servo_obs
        self._base_action = self.base_action(servo_obs)
        values = {
            **now,
            "base_action": self._base_action,
            "feature_velocity": np.clip(velocity, -10, 10),
            "applied_action": self._applied,
        }
        if self.error_gain:  # the feature error, amplified: a linear policy's feedback
            visible = np.repeat(now["visible"] > 0.5, 2)
            error = np.where(visible, uv - now["uv_star"].ravel(), 0.0)
            values["feature_error"] = np.clip(self.error_gain * error, -10, 10)
        return self.layout.pack(**values)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset the servo env (``options`` as in ``ServoEnv.reset``) and the base policy."""
        servo_obs, info = self.env.reset(seed=seed, options=options)
        if self._policy is not None:
            self._policy.reset(self.env)
        self._features = servo_obs
        self._applied = self._zero
        return self._observation(servo_obs), {**info, "base_action": self._base_action.copy()}

    def step(self, action):
        """Apply the base action plus ``residual_scale`` times the correction."""
        applied = residual_applied(action, self._base_action, self.residual_scale)
        if self._tell_applied is not None:
            self._tell_applied(applied)
        servo_obs, reward, term, trunc, info = self.env.step(applied)
        self._applied = applied
        obs = self._observation(servo_obs)
        extra: dict[str, Any] = {
            "base_action": self._base_action.copy(),
            "applied_action": applied.copy(),
        }
        return obs, reward, term, trunc, {**info, **extra}


class ResizeImage(gym.ObservationWrapper):
    """The image of an "image" or "dict" observation resized to ``size`` (box filter).

    ``vsgym.envs.layout.resized_image``, as the servo envs' ``obs_image_size`` does.

    Args:
        env: an env whose observation is an image ``Box`` (H, W, 3) uint8 or a ``Dict``
            holding one under "image".
        size: (width, height) of the new image, px.

    Raises:
        TypeError: the observation holds no image.
        ValueError: a size that is not two positive integers.
    """

    def __init__(self, env: gym.Env, size: tuple[int, int] = (84, 84)) -> None:
        super().__init__(env)
        if len(tuple(size)) != 2 or not all(
            isinstance(v, int | np.integer) and v > 0 for v in size
        ):
            raise ValueError(f"size must be (width, height), two positive integers, got {size!r}")
        self.size = (int(size[0]), int(size[1]))
        image = spaces.Box(0, 255, (self.size[1], self.size[0], 3), dtype=np.uint8)
        space = env.observation_space
        if isinstance(space, spaces.Dict) and "image" in space.spaces:
            self.observation_space = spaces.Dict({**space.spaces, "image": image})
        elif isinstance(space, spaces.Box) and space.dtype == np.uint8 and space.shape[-1:] == (3,):
            self.observation_space = image
        else:
            raise TypeError(f"ResizeImage needs an image observation, got {space}")

    def _resize(self, image: np.ndarray) -> np.ndarray:
        return resized_image(image, self.size)

    def observation(self, observation):
        """The observation with its image resized."""
        if isinstance(observation, dict):
            return {**observation, "image": self._resize(observation["image"])}
        return self._resize(observation)
