"""stable-baselines3 on the batched servo envs: a ``VecEnv`` over ``BatchedServoEnv``.

``BatchedVecEnv`` gives SB3 what it expects of a vectorized env (auto-reset at once,
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` for a
sub-env whose episode ended, ``is_success`` for its success rate) while the N sub-envs
step together in numpy::

    from stable_baselines3 import PPO
    from vsgym.envs.sb3_vec import make_batched_vec_env

    venv = make_batched_vec_env("vsgym/PinholeServo-v0", 256, seed=0)
    PPO("MlpPolicy", venv).learn(100_000)

Needs the ``[train]`` extra (stable-baselines3); nothing else in ``vsgym.envs`` imports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from vsgym.envs.batched import BatchedServoEnv

__all__ = ["BatchedVecEnv", "make_batched_vec_env", "FINAL_INFO_KEYS"]

FINAL_INFO_KEYS: tuple[str, ...] = (
    "is_success",
    "end_reason",
    "feature_error",
    "pose_error_m",
    "rotation_error_deg",
)
"""What the info of an ended episode holds besides SB3's keys."""


def make_batched_vec_env(
    env_id: str, n_envs: int, *, seed: int | None = None, **env_kwargs: Any
) -> BatchedVecEnv:
    """The SB3 ``VecEnv`` of ``n_envs`` batched sub-envs of ``env_id`` (seeded seed + i).

    Raises:
        gymnasium.error.Error: an id without a batched version.
        TypeError, ValueError: bad arguments (as ``BatchedServoEnv`` raises them).
    """
    import vsgym.envs  # noqa: F401  (registers the ids)

    spec = gym.spec(env_id)
    if spec.vector_entry_point is None:
        raise gym.error.Error(f"{env_id} has no batched version (no vector_entry_point)")
    envs = gym.make_vec(
        env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **env_kwargs
    )
    venv = BatchedVecEnv(envs.unwrapped)
    if seed is not None:
        venv.seed(seed)
    return venv


class BatchedVecEnv(VecEnv):
    """A ``BatchedServoEnv`` as a stable-baselines3 ``VecEnv``.

    ``step_wait`` steps every sub-env; a sub-env whose episode ended is reset at once:
    its observation is the new episode's, and its info holds ``terminal_observation``
    (the last observation of the ended episode), ``TimeLimit.truncated`` (truncated and
    not terminated) and ``FINAL_INFO_KEYS``; the other infos are empty dicts. Seeds
    given by ``seed(s)`` reach the sub-envs (s + i) at the next ``reset``.
    ``get_attr`` and ``env_method`` act on the batched env (one object for every index).

    Args:
        env: the batched env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``).
    """

    def __init__(self, env: BatchedServoEnv) -> None:
        if not isinstance(env, BatchedServoEnv):
            raise TypeError(f"env must be a BatchedServoEnv, got {type(env).__name__}")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        """Reset every sub-env (with the seeds of ``seed()``, if any).

        Raises:
            ValueError: reset options were set (``set_options``): the batched env has none.
        """
        if any(self._options):
            raise ValueError(f"the batched env takes no reset options, got {self._options[0]}")
        obs, _ = self.env.reset(seed=list(self._seeds))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of the next ``step_wait``."""
        self._actions = actions

    def step_wait(self):
        """Step every sub-env, reset those that ended (see the class docstring)."""
        if self._actions is None:
            raise ValueError("step_async() must come before step_wait()")
        env = self.env
        obs, reward, terminated, truncated, info = env.raw_step(self._actions)
        self._actions = None
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(done)
        if len(ended):
            for i in ended:
                final = {key: _scalar(info[key][i]) for key in FINAL_INFO_KEYS}
                final["terminal_observation"] = obs[i].copy()
                final["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i] = final
            obs[done] = env.reset_subenvs(done)[0]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Close the batched env."""
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute, once per index."""
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batched env (shared by every sub-env)."""
        setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call a method of the batched env once, its result repeated per index."""
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """No sub-env is wrapped."""
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No images: the batched env does not render."""
        return [None] * self.num_envs


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value
