"""The feature servo envs batched: N free-flying cameras stepped at once in numpy.

``BatchedServoEnv`` is a ``gymnasium.vector.VectorEnv`` of N sub-envs of a feature servo
id (``vsgym/PinholeServo-v0``, ``ZoomServo-v0``, ``FisheyeServo-v0``), registered as their
``vector_entry_point``::

    envs = gym.make_vec("vsgym/PinholeServo-v0", num_envs=1024,
                        vectorization_mode="vector_entry_point")

(``gym.make_vec`` picks it by default for these ids; ``vectorization_mode="sync"`` or
``"async"`` gives PyBullet sub-envs, as for every other id.)

Each sub-env has the configuration of ``gym.make(id, **kwargs)`` (its ``SensorConfig``
and ``ServoTask`` come from ``servo_env.env_parts``: camera model, target, goal, start
sampler, success tolerances), the same observation and action layout and the same
reward; the arm and PyBullet are replaced by the exact SE(3) motion of the camera (the
exponential of ``vsgym.geometry.se3_exp``, as in the free-camera simulator), so a policy
trained here runs unchanged on the PyBullet env. ``FreeServoEnv`` is its single-env view (a
``gymnasium.Env``, N = 1); ``vsgym.envs.sb3_vec.BatchedVecEnv`` the stable-baselines3
adapter.

Conventions: poses as 4x4 matrices, ``T_wc`` maps camera-frame coordinates into the
world frame; twists (v, omega) in the current camera frame; pixels (u, v).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.seeding import np_random
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from scipy.spatial.transform import Rotation

from vsgym._checks import choice, finite_scalar, positive_int
from vsgym._types import Pose
from vsgym.envs.actuation import TwistAction
from vsgym.envs.layout import scaled_pixels, servo_layout
from vsgym.envs.servo_env import ServoEnv, constructor_arguments
from vsgym.envs.task import (
    MAX_FEATURE_ERROR,
    START_TRIES,
    draw_start_candidates,
    rewind_start_draws,
    servo_reward,
)
from vsgym.geometry import invert, make_pose, transform_points

__all__ = [
    "BatchedServoEnv",
    "FreeServoEnv",
    "CONTROL_DT",
]

CONTROL_DT = 8 * (1.0 / 240.0)
"""Duration of a step, s: the arm's control period (8 physics steps of 1/240 s)."""

# the PyBullet env's arguments that only make sense with PyBullet: allowed at one value
_FIXED = {"feature_source": "true", "obs_mode": "features", "target_speed": 0.0}
_SYNC = "sync"  # gym.make_vec's mode for PyBullet sub-envs
_NOISE_STREAM = 0x6E015E  # entropy added to the seed of the pixel noise's generator


class BatchedServoEnv(gym.vector.VectorEnv):
    """N eye-in-hand cameras servoing at once: the feature servo envs without PyBullet.

    **Sub-envs**: each is the env ``gym.make(id, **kwargs)`` with ``obs_mode="features"``
    and ``feature_source="true"`` (the only ones allowed), in which the arm executes the
    commanded twist exactly: ``T_wc <- T_wc exp(dt (v, omega))`` with ``dt`` = 1/30 s (the
    arm's control period). The PyBullet env's arm follows the twist through its Jacobian
    (kinematic control) or its motors (velocity control): the poses agree to ~1e-4 per
    step; this env has no joint limits and no reach check.

    **Action** (``single_action_space``: ``Box(-1, 1, (6,))``, 7 with zoom; batched
    ``(num_envs, 6)``): the unit camera twist (v, omega) in the camera frame, times
    ``max_speed`` (m/s) and ``max_rotation_speed`` (rad/s); with zoom a 7th entry is the
    focal rate as a fraction of the lens' largest rate (the focal clipped to the lens
    range). Finite actions are clipped to [-1, 1]; NaN or infinite ones raise
    ``ValueError``.

    **Observation** (``single_observation_space``: ``Box(-10, 10, (5n + 1,), float32)``):
    ``vsgym.envs.layout.servo_layout``, as in the PyBullet env: current pixels and
    reference pixels scaled to [-1, 1] over the image (0 for a lost point), visibility
    (0 / 1), the focal scaled to [-1, 1] over the zoom range (0 without zoom). Pixels are
    the exact projection through the true camera, plus Gaussian ``pixel_noise`` (px).

    **Reward** (``vsgym.envs.task.servo_reward``, the PyBullet env's; each term in
    ``info["reward_terms"]``): ``progress``, the change of the potential -3 log(e +
    1e-3) over the step (e: the feature error, mean distance of the visible points to the
    reference in image sizes, 2 if none; measured after the reset and after each step);
    ``time`` -0.01; ``success`` +10; ``failure`` -(``failure_penalty`` + 22.8 + 0.01 x
    the steps left to the horizon) on a lost point.

    **Start**: the goal pose displaced as in ``ServoTask.sample_start`` (translation
    normal with std 0.05 m x ``difficulty``, rotation vector uniform in
    +-``start_rotation`` x ``difficulty``, default (10, 10, 30) deg), redrawn until every
    point is visible; the focal at ``focal``.
    Sub-env i draws from its own generator, seeded ``seed + i`` by ``reset(seed=seed)``,
    in the order of the PyBullet env (the error model's draws, then the start draws): a
    sub-env seeded s starts where ``gym.make(id).reset(seed=s)`` starts, and goes on with
    the episodes of that env reset again and again, except where the PyBullet env
    rejects a draw that its arm cannot reach (rare; this env has no IK check). With
    ``start_draws="fast"`` a sub-env draws its candidates in blocks from its generator:
    the same distribution, other starts than the PyBullet env's. The pixel noise comes
    from one generator of the whole batch (derived from the first seed).

    **Episode end**: terminated on success (camera within ``success_translation`` m and
    ``success_rotation`` deg of the goal) or on a lost point; truncated at ``horizon``
    steps (and at ``max_episode_steps``, if given). Sub-envs reset themselves
    (``autoreset_mode``, Gymnasium's ``AutoresetMode``: "NextStep" (default; the step
    after an episode end returns the reset observation, reward 0), "SameStep" (the reset
    observation at once, the last one in ``info["final_obs"]``, its info in
    ``info["final_info"]``) or "Disabled" (``reset(options={"reset_mask": mask})``).

    **Info** (arrays over the sub-envs, each key with its ``_key`` mask): ``is_success``,
    ``end_reason`` ("success", "lost_features" or None), ``pose_error_m``,
    ``rotation_error_deg``, ``feature_error``, ``visible_count``, ``visible`` (num_envs,
    n), ``uv`` (num_envs, n, 2), ``focal`` and, after a step, ``reward_terms``.

    Args:
        num_envs: number of sub-envs.
        autoreset_mode: an ``AutoresetMode`` or its value.
        max_episode_steps: an extra time limit, as ``gym.make``'s (the ids have none).
        start_draws: "exact" (the PyBullet env's streams, see **Start**) or "fast" (each
            resetting sub-env draws its candidates in blocks: the same distribution, other
            draws, fewer Python calls; what makes resets cheap when episodes are short).
        **kwargs: the PyBullet env's arguments (``ServoEnv``): camera, zoom, target,
            target_scale, image_size, focal, xi, difficulty, pixel_noise, max_speed,
            max_rotation_speed, success_translation, success_rotation, lens,
            failure_penalty, horizon (default 300), start_rotation; ``control`` and
            the render settings but ``render_mode`` are accepted and ignored, the
            calibration errors only consume their draws (no nominal model here); other
            values of feature_source, obs_mode, target_speed or render_mode raise.

    Raises:
        TypeError: an argument ``ServoEnv`` does not take.
        ValueError: a bad value, or one this env cannot simulate (the message names it).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        start_draws: str = "exact",
        **kwargs: Any,
    ) -> None:
        self.num_envs = positive_int("num_envs", num_envs)
        self.start_draws = choice("start_draws", start_draws, ("exact", "fast"))
        modes = tuple(m.value for m in AutoresetMode)
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        self.autoreset_mode = AutoresetMode(choice("autoreset_mode", mode, modes))
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.time_limit = (
            None
            if max_episode_steps is None
            else positive_int("max_episode_steps", max_episode_steps)
        )
        args = constructor_arguments(ServoEnv, (), kwargs)  # TypeError names a wrong one
        for name, allowed in _FIXED.items():
            if args[name] != allowed:
                raise ValueError(
                    f"the batched env needs {name}={allowed!r}, got {args[name]!r} "
                    f"(PyBullet sub-envs: gym.make_vec(..., vectorization_mode={_SYNC!r}))"
                )
        if args["render_mode"] is not None:
            raise ValueError(
                f"the batched env does not render, got render_mode={args['render_mode']!r} "
                f"(PyBullet sub-envs: gym.make_vec(..., vectorization_mode={_SYNC!r}))"
            )
        choice("control", args["control"], ("velocity", "kinematic"))
        self.sensor, self.task = ServoEnv.parts(**kwargs)
        if self.task.errors.true_system.varies:
            raise ValueError(
                "the batched env has one true system; got true_system="
                f"{self.task.errors.true_system.to_dict()} (PyBullet sub-envs: "
                f"gym.make_vec(..., vectorization_mode={_SYNC!r}))"
            )
        self.horizon = self.task.horizon
        self.camera0 = self.sensor.camera()
        self.lens = self.camera0.zoom
        self.dt = CONTROL_DT
        self.max_twist = np.array(
            [finite_scalar("max_speed", args["max_speed"], positive=True)] * 3
            + [finite_scalar("max_rotation_speed", args["max_rotation_speed"], positive=True)] * 3
        )
        self.pixel_noise = float(self.sensor.pixel_noise)
        task, cam = self.task, self.camera0
        self.n_points = task.n_points
        self.layout = servo_layout(self.n_points)
        self._slices = self.layout.slices()
        self.single_action_space = TwistAction(self.max_twist, self.lens is not None).space
        self.single_observation_space = self.layout.space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.goal: Pose = task.goal_pose()
        self._X_w = transform_points(task.T_wt0, task.target.points)  # (n, 3) world frame
        # the reference image as the PyBullet env takes it (true features: exact, no noise)
        X_goal = transform_points(invert(self.goal) @ task.T_wt0, task.target.points)
        self.uv_star = cam.project(X_goal)[0]
        self._size = np.array([cam.width, cam.height], dtype=float)
        self._star_obs = scaled_pixels(
            self.uv_star, np.ones(self.n_points, bool), cam.width, cam.height
        ).ravel()
        n = self.num_envs
        self._T = np.broadcast_to(self.goal, (n, 4, 4)).copy()
        self._f = np.full(n, cam.f)
        self._steps = np.zeros(n, dtype=np.int64)
        self._e_prev = np.zeros(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._noise_rng: np.random.Generator | None = None
        self._ended = np.zeros(n, dtype=bool)  # episode ended at the last step
        self._obs = np.zeros((n, self.layout.size), dtype=np.float32)
        self._started = False
        self._draws = _Acceptance()  # of the start draws: sizes their chunks
        # "fast" draws: blocks of about two acceptances, from a fixed calibration draw
        calibration = np.random.default_rng(0)
        ok = self._check_starts(
            calibration.random((512, 3)), calibration.standard_normal((512, 3))
        )[0]
        self._fast_chunk = int(np.clip(np.ceil(2.0 / max(ok.mean(), 1e-3)), 1, 64))
        # ErrorRanges.sample draws focal, pp (2), xi (fisheye) and one depth per point, each
        # one uniform double: as many as Generator.random(k) (a test checks the streams)
        self._error_draws = 3 + hasattr(self.camera0, "xi") + self.n_points

    # --- state, read-only -----------------------------------------------------------------
    @property
    def camera_poses(self) -> Pose:
        """(num_envs, 4, 4) camera poses T_wc now (world frame; a copy)."""
        return self._T.copy()

    @property
    def focal(self) -> np.ndarray:
        """(num_envs,) focal lengths now, px (a copy)."""
        return self._f.copy()

    @property
    def steps(self) -> np.ndarray:
        """(num_envs,) steps since each sub-env's last reset (a copy)."""
        return self._steps.copy()

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env (or those of ``options["reset_mask"]``).

        Args:
            seed: None (each sub-env goes on with its generator; fresh entropy at first),
                an int s (sub-env i seeded s + i) or one seed (or None) per sub-env.
            options: None, or ``{"reset_mask": (num_envs,) bool array}``.

        Raises:
            ValueError: a seed list of the wrong length, an unknown option, a bad mask.
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: one per sub-env ({n}), got {len(seeds)}")
        mask = np.ones(n, dtype=bool)
        if options is not None:
            if not isinstance(options, dict):
                raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
            unknown = [k for k in options if k != "reset_mask"]
            if unknown:
                raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: 'reset_mask'")
            if "reset_mask" in options:
                mask = np.asarray(options["reset_mask"])
                if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                    raise ValueError(
                        f"options['reset_mask'] must be a ({n},) bool array with a True entry"
                    )
        first = next((s for s in seeds if s is not None), None)
        if first is not None or self._noise_rng is None:
            self._noise_rng = _noise_generator(first)
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = np_random(int(seeds[i]))[0]
            elif self._rngs[i] is None:
                self._rngs[i] = np_random(None)[0]
        obs, info = self.reset_subenvs(mask)
        self._obs[mask] = obs
        self._ended[mask] = False
        self._started = True
        return self._obs.copy(), _scatter(info, mask)

    def step(self, actions):
        """Step every sub-env; ended ones reset as ``autoreset_mode`` says."""
        if not self._started:
            raise ValueError("call reset() before step(): this env has no episode yet")
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(
                f"sub-envs {np.flatnonzero(self._ended).tolist()} ended: reset them with "
                "reset(options={'reset_mask': mask}) (autoreset_mode='Disabled')"
            )
        restart = self._ended.copy() if mode == AutoresetMode.NEXT_STEP else None
        obs, reward, terminated, truncated, raw = self.raw_step(actions)
        ended = terminated | truncated
        if restart is not None and restart.any():
            rows, rinfo = self.reset_subenvs(restart)
            obs[restart], reward[restart] = rows, 0.0
            terminated[restart] = truncated[restart] = False
            ended[restart] = False
            info = _overlay(raw, rinfo, restart)
        elif mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            final_info = _masked(raw, ended)
            rows, rinfo = self.reset_subenvs(ended)
            obs[ended] = rows
            info = _overlay(raw, rinfo, ended)
            info.update(final_obs=final_obs, _final_obs=ended.copy())
            info.update(final_info=final_info, _final_info=ended.copy())
        else:
            info = _scatter(raw, np.ones(self.num_envs, dtype=bool))
        self._ended = ended if mode != AutoresetMode.SAME_STEP else np.zeros_like(ended)
        self._obs = obs
        return obs.copy(), reward, terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        """Nothing to release (no PyBullet client)."""

    # --- the batched kernels (the SB3 adapter calls them directly) ------------------------
    def raw_step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step every sub-env once, without any reset (episode ends are only reported).

        Returns:
            (obs, reward, terminated, truncated, info), arrays over the sub-envs.

        Raises:
            ValueError: actions of the wrong shape, or NaN or infinite entries.
        """
        a = np.asarray(actions, dtype=float)
        shape = (self.num_envs,) + self.single_action_space.shape
        if a.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions of sub-envs {bad} contain NaN or infinite values")
        a = np.clip(a, -1.0, 1.0)
        self._move(a[:, :6] * self.max_twist * self.dt)
        if self.lens is not None:
            lens = self.lens
            rate = np.clip(a[:, 6] * lens.max_rate, -lens.max_rate, lens.max_rate)
            self._f = np.clip(self._f + rate * self.dt, lens.f_min, lens.f_max)
        self._steps += 1
        uv, visible = self._measure(self._T, self._f)
        e = self._feature_error(uv, visible, self._f)
        t_err, r_err = self._pose_errors(self._T)
        success = (t_err < self.task.success_translation) & (r_err < self.task.success_rotation)
        lost = ~visible.all(axis=1)
        terms = servo_reward(
            self._e_prev,
            e,
            success,
            lost & ~success,
            self.horizon - self._steps,
            self.task.failure_penalty,
        )
        self._e_prev = e
        reward = terms["progress"] + terms["time"] + terms["success"] + terms["failure"]
        terminated = success | lost
        limit = self.horizon if self.time_limit is None else min(self.horizon, self.time_limit)
        truncated = ~terminated & (self._steps >= limit)
        info = self._info(uv, visible, e, t_err, r_err, success, lost, self._f)
        info["reward_terms"] = terms
        return self._observe(uv, visible, self._f), reward, terminated, truncated, info

    def reset_subenvs(self, mask: np.ndarray) -> tuple[np.ndarray, dict]:
        """Start a new episode in the sub-envs of ``mask`` (their generators go on).

        Returns:
            Their observations (k, 5n + 1) and info arrays (k entries each).
        """
        idx = np.flatnonzero(mask)
        rngs = [self._rngs[i] for i in idx]
        if any(g is None for g in rngs):
            raise ValueError("call reset() before step(): this env has no episode yet")
        for g in rngs:  # the error model's draws, in the PyBullet env's order (stream only)
            g.random(self._error_draws)
        T = self._sample_starts(rngs)
        f = np.full(len(idx), self.camera0.f)
        self._T[idx], self._f[idx], self._steps[idx] = T, f, 0
        uv, visible = self._measure(T, f)
        e = self._feature_error(uv, visible, f)
        self._e_prev[idx] = e
        t_err, r_err = self._pose_errors(T)
        no = np.zeros(len(idx), dtype=bool)
        return self._observe(uv, visible, f), self._info(uv, visible, e, t_err, r_err, no, no, f)

    def _sample_starts(self, rngs: list[np.random.Generator]) -> Pose:
        """Start poses T_wc (k, 4, 4): ``ServoTask.sample_start``'s draws, checks batched.

        "exact" draws: each generator draws a chunk of candidates in the single env's order
        (rotation vector, then translation, per candidate), every chunk of every sub-env
        is checked at once, and a generator whose first visible candidate is not its
        chunk's last is rewound to just after it (the stream of ``sample_start``, which
        stops there). "fast" draws: each generator draws a block of candidates in two
        calls (the same distribution, another stream), nothing is rewound.
        """
        exact = self.start_draws == "exact"
        out = np.empty((len(rngs), 4, 4))
        tries = np.zeros(len(rngs), dtype=int)
        pending = np.arange(len(rngs))
        rounds = 0
        while len(pending):
            if exact:  # about one acceptance per chunk, then larger chunks for the few left
                chunk = int(np.clip(np.ceil((1 + rounds) / self._draws.rate), 1, 64))
            else:  # fixed by the configuration: a sub-env's stream is its own
                chunk = self._fast_chunk
            rounds += 1
            U = np.empty((len(pending), chunk, 3))
            Z = np.empty((len(pending), chunk, 3))
            states = []
            for row, k in enumerate(pending):
                g = rngs[k]
                if not exact:
                    g.random(out=U[row])
                    g.standard_normal(out=Z[row])
                    continue
                states.append(draw_start_candidates(g, chunk, (U[row], Z[row]))[0])
            ok, R, p = self._check_starts(U.reshape(-1, 3), Z.reshape(-1, 3))
            ok = ok.reshape(len(pending), chunk)
            first = ok.argmax(axis=1)
            found = ok.any(axis=1) & (tries[pending] + first < START_TRIES)
            n_drawn = np.where(found, first + 1, chunk)
            self._draws += (int(found.sum()), int(n_drawn.sum()))
            R, p = R.reshape(len(pending), chunk, 3, 3), p.reshape(len(pending), chunk, 3)
            for row in np.flatnonzero(found):
                k = pending[row]
                out[k] = make_pose(R[row, first[row]], p[row, first[row]])
                if exact and first[row] < chunk - 1:  # rewind to just after the accepted one
                    rewind_start_draws(rngs[k], states[row], first[row] + 1)
            tries[pending] += n_drawn
            pending = pending[~found]
            if len(pending) and tries[pending].min() >= START_TRIES:
                raise RuntimeError(
                    f"no start pose with the target in view in {START_TRIES} draws "
                    f"({len(pending)} sub-envs; lower difficulty)"
                )
        return out

    def _check_starts(self, U: np.ndarray, Z: np.ndarray):
        """Which candidate starts (M,) see every point, and their rotations and positions.

        ``U`` (M, 3) uniform in [0, 1) and ``Z`` (M, 3) standard normal draws: the poses of
        ``ServoTask.start_candidates``.
        """
        _, _, R, p = self.task.start_candidates(U, Z)
        X = (self._X_w[None] - p[:, None]) @ R
        m, valid = self.camera0.project_normalized(X)
        uv = self._pixels(m, np.full(len(X), self.camera0.f))
        return (valid & self.camera0.in_image(uv)).all(axis=1), R, p

    def _move(self, xi: np.ndarray) -> None:
        """T_wc <- T_wc exp(xi) for body-frame twists times dt, xi (num_envs, 6).

        ``vsgym.geometry.se3_exp`` without its (k, 3, 3) temporaries: the rotation from
        ``Rotation.from_rotvec``, the translation J(omega) v = v + a omega x v + b omega x
        (omega x v) with the same a, b (and their Taylor series for small angles).
        """
        v, w = xi[:, :3], xi[:, 3:]
        R = Rotation.from_rotvec(w).as_matrix()
        theta2 = np.einsum("ij,ij->i", w, w)
        theta = np.sqrt(theta2)
        small = theta < 1e-4
        ts = np.where(small, 1.0, theta)
        a = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
        b = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (ts - np.sin(ts)) / ts**3)
        wv = _cross(w, v)
        t = v + a[:, None] * wv + b[:, None] * _cross(w, wv)
        T = self._T
        T[:, :3, 3] += np.einsum("kij,kj->ki", T[:, :3, :3], t)
        T[:, :3, :3] = T[:, :3, :3] @ R

    def _pose_errors(self, T: Pose) -> tuple[np.ndarray, np.ndarray]:
        """``vsgym.geometry.pose_error(T, goal)`` (m, rad), for the goal's fixed frame."""
        trans = np.linalg.norm(T[:, :3, 3] - self.goal[:3, 3], axis=-1)
        R = self.goal[:3, :3].T @ T[:, :3, :3]
        axis = np.stack(
            [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1
        )
        sin = 0.5 * np.sqrt(np.einsum("ij,ij->i", axis, axis))
        cos = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
        return trans, np.arctan2(sin, cos)

    def _points_in_camera(self, T: Pose) -> np.ndarray:
        """(k, n, 3) target points in the frames of cameras at T_wc (k, 4, 4)."""
        return (self._X_w[None] - T[:, None, :3, 3]) @ T[:, :3, :3]

    def _measure(self, T: Pose, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (k, n, 2) through the true camera at focal ``f`` (k,), and visibility."""
        cam = self.camera0
        m, valid = cam.project_normalized(self._points_in_camera(T))
        uv = self._pixels(m, f)
        visible = valid & cam.in_image(uv)
        if self.pixel_noise > 0:
            uv = uv + self._noise_rng.normal(0.0, self.pixel_noise, uv.shape)
        return uv, visible

    def _pixels(self, m: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Pixels (k, n, 2) of normalized points through the camera at focal ``f`` (k,).

        ``Camera.to_pixels`` with one focal per sub-env (the same operations).
        """
        cam = self.camera0
        x, y, fk = m[..., 0], m[..., 1], f[:, None]
        return np.stack([fk * (x + cam.skew * y) + cam.u0, cam.aspect * fk * y + cam.v0], -1)

    def _feature_error(self, uv: np.ndarray, visible: np.ndarray, f: np.ndarray) -> np.ndarray:
        """``task.feature_error`` per sub-env: mean over visible points, 2 if none.

        With zoom, the pixels are rescaled to the reference focal first (as there).
        """
        if self.lens is not None:
            centre = np.array([self.camera0.u0, self.camera0.v0])
            uv = centre + (uv - centre) * (self.camera0.f / f)[:, None, None]
        with np.errstate(invalid="ignore"):
            r = (uv - self.uv_star) / self._size
            d = np.sqrt(np.einsum("...i,...i->...", r, r))
        count = visible.sum(axis=1)
        total = np.where(visible, d, 0.0).sum(axis=1)
        return np.where(count > 0, total / np.maximum(count, 1), MAX_FEATURE_ERROR)

    def _observe(self, uv: np.ndarray, visible: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Observations (k, 5n + 1) float32: ``servo_layout`` packed as the PyBullet env's."""
        k, s = len(uv), self._slices
        obs = np.empty((k, self.layout.size), dtype=np.float32)
        with np.errstate(invalid="ignore"):
            scaled = np.where(visible[..., None], uv / self._size * 2 - 1, 0.0)
        obs[:, s["uv"]] = np.clip(scaled, -10, 10).reshape(k, -1)
        obs[:, s["uv_star"]] = self._star_obs
        obs[:, s["visible"]] = visible
        if self.lens is None:
            obs[:, s["focal"]] = 0.0
        else:
            lens = self.lens
            obs[:, s["focal"]] = ((f - lens.f_min) / (lens.f_max - lens.f_min) * 2 - 1)[:, None]
        return obs

    def _info(self, uv, visible, e, t_err, r_err, success, lost, f) -> dict[str, Any]:
        reason = np.full(len(e), None, dtype=object)
        reason[lost & ~success] = "lost_features"
        reason[success] = "success"
        return {
            "pose_error_m": t_err,
            "rotation_error_deg": np.rad2deg(r_err),
            "feature_error": e,
            "visible_count": visible.sum(axis=1),
            "visible": visible,
            "end_reason": reason,
            "is_success": success.copy(),
            "uv": uv,
            "focal": f.copy(),
        }


class _Acceptance:
    """Running acceptance rate of the start draws (accepted + 1) / (drawn + 2)."""

    def __init__(self) -> None:
        self.accepted, self.drawn = 0, 0

    def __iadd__(self, counts: tuple[int, int]) -> _Acceptance:
        self.accepted += counts[0]
        self.drawn += counts[1]
        return self

    @property
    def rate(self) -> float:
        return (self.accepted + 1) / (self.drawn + 2)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (k, 3) arrays (``np.cross`` without its overhead)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _noise_generator(seed: int | None) -> np.random.Generator:
    """The pixel noise's generator: a stream of its own, derived from ``seed``."""
    return np.random.default_rng(None if seed is None else [int(seed), _NOISE_STREAM])


def _scatter(info: dict, mask: np.ndarray) -> dict:
    """Info of the sub-envs of ``mask`` as num_envs-long arrays, with ``_key`` masks."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _scatter(value, mask)
        elif mask.all():
            out[key] = value
        else:
            full = np.zeros((len(mask),) + value.shape[1:], dtype=value.dtype)
            if value.dtype == object:
                full[:] = None
            full[mask] = value
            out[key] = full
        out[f"_{key}"] = mask.copy()
    return out


def _overlay(info: dict, rows: dict, mask: np.ndarray) -> dict:
    """Step info (every sub-env) with the entries of ``mask`` replaced by reset info."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key in rows and not isinstance(value, dict):
            value = value.copy()
            value[mask] = rows[key]
            out[key], out[f"_{key}"] = value, np.ones(len(mask), dtype=bool)
        elif isinstance(value, dict):  # only after a step: the reset sub-envs have none
            out[key] = _masked(value, ~mask)
            out[f"_{key}"] = ~mask
        else:
            out[key], out[f"_{key}"] = value, ~mask
    return out


def _masked(info: dict, mask: np.ndarray) -> dict:
    """A copy of full info arrays whose ``_key`` masks say ``mask``."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        out[key] = _masked(value, mask) if isinstance(value, dict) else np.copy(value)
        out[f"_{key}"] = mask.copy()
    return out


class FreeServoEnv(gym.Env):
    """One sub-env of ``BatchedServoEnv`` as a ``gymnasium.Env`` (its single-env view).

    Spaces, reward, start and episode end as in ``BatchedServoEnv`` (``num_envs=1``);
    ``info`` holds the same keys as scalars. ``reset(seed=s)`` starts where
    ``BatchedServoEnv``'s sub-env seeded s starts (and ``gym.make(id).reset(seed=s)``).

    Args:
        **kwargs: as for ``BatchedServoEnv`` (the ``ServoEnv`` arguments).
    """

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        self.batch = BatchedServoEnv(1, autoreset_mode=AutoresetMode.DISABLED, **kwargs)
        self.action_space = self.batch.single_action_space
        self.observation_space = self.batch.single_observation_space
        self._started = False

    @property
    def layout(self):
        """The ``ObservationLayout`` of the observation."""
        return self.batch.layout

    @property
    def camera_pose(self) -> Pose:
        """The camera pose T_wc now (world frame)."""
        return self.batch.camera_poses[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (``seed``: this env's generator, as ``gymnasium.Env.reset``)."""
        if options:
            raise ValueError(f"unknown reset option {next(iter(options))!r}; none allowed")
        super().reset(seed=seed)
        b = self.batch
        b._rngs[0] = self.np_random  # the env's generator draws the starts
        if seed is not None or b._noise_rng is None:
            b._noise_rng = _noise_generator(seed)
        obs, info = b.reset_subenvs(np.ones(1, dtype=bool))
        b._started = self._started = True
        return obs[0], _row(info)

    def step(self, action):
        """One step of the camera (see ``BatchedServoEnv``)."""
        if not self._started:
            raise ValueError("call reset() before step(): this env has no episode yet")
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, reward, terminated, truncated, info = self.batch.raw_step(a[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _row(info)


def _row(info: dict) -> dict:
    out = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _row(value)
        else:
            v = value[0]
            out[key] = v.item() if isinstance(v, np.generic) else v
    return out
