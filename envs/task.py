"""Servo tasks: the target, the goal, the start sampler, the error model, reward and success.

A task is what an episode asks of the camera, independent of how the camera measures
(``vsgym.envs.sensor``) and how the arm moves (``vsgym.envs.robot``):

- ``ServoTask``: bring the camera back to the goal pose in front of a static target,
  from a random displacement of it, with a nominal model whose calibration and depth
  errors are drawn per episode (``ErrorModel``); reward ``servo_reward``: progress of the
  log of the feature error, -0.01 per step, a success reward and a failure cost bounded so
  that every success returns more than every failure from the same start and quitting never
  pays (the reward contract, ``servo_reward``).
- ``MovingTargetTask``: the same target moving on a smooth random trajectory (bounded
  speed and acceleration, occasional direction changes, seeded); the camera must track
  the goal, which moves with the target.

``draw_episode(rng, world)`` draws a task's per-episode target size and distance
(``target_scale_range``, ``goal_distance_range``; nothing without them) before the start
pose. ``advance(dt, world)`` is the hook through which a task changes the scene between two
measurements: a new task (a varying true system, a new reward) is a subclass, never a
copy of the env's step loop.

Conventions: poses as 4x4 matrices, ``T_ab`` maps frame-b coordinates into frame a;
camera frame x right, y down, z forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from vsgym._checks import all_true, choice, finite_scalar
from vsgym._types import Pose
from vsgym.cameras import Camera, ZoomLens
from vsgym.envs.sensor import EyeInHandCamera, Measurement
from vsgym.envs.world import World
from vsgym.errors import ERROR_NAMES, ErrorRanges, ModelError, TrueSystemRanges
from vsgym.geometry import (
    invert,
    make_pose,
    pose_error,
    pose_from_rotvec,
    relative_pose_error,
    transform_points,
)
from vsgym.targets import TARGET_NAMES, Target, get_target

__all__ = [
    "EpisodeModel",
    "ErrorModel",
    "ERROR_NAMES",
    "ServoTask",
    "MovingTargetTask",
    "StepState",
    "Outcome",
    "feature_error",
    "servo_reward",
    "failure_cost",
    "progress_potential",
    "LOOK_DOWN",
    "vertex_depth_errors",
    "target_motion",
]

LOOK_DOWN = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Rotation of a camera looking straight down: x_c = -y_w, y_c = -x_w, z_c = -z_w."""

GOAL_POSITION = (0.40, 0.0, 0.50)
"""World position of the camera at the goal, metres (in front of the arm)."""

PROGRESS_SCALE = 3.0
"""Reward per unit decrease of the log of the feature error (``progress_potential``)."""
PROGRESS_FLOOR = 1e-3
"""Added to the feature error under the log: about 0.1 px on a 128 px image."""
TIME_COST = 0.01
"""Reward lost per step."""
SUCCESS_MARGIN = 10.0
"""The least a success returns above any failure from the same start."""
MAX_FEATURE_ERROR = 2.0
"""The largest feature error (``feature_error`` with no point in view)."""
TARGET_SCALE_LEVELS = 9
"""A per-episode target scale is one of this many evenly spaced values of its range: the
world builds one body per size and keeps it (PyBullet never frees a body's shapes)."""


@dataclass(frozen=True)
class EpisodeModel:
    """What an analytic controller may know in an episode: the (wrong) model and the goal.

    (Not ``vsgym.controllers.robustness.NominalModel``, the robustness module's camera and
    depths at the goal: this one also carries the reference image and the env's units.)

    Attributes:
        camera: the nominal camera (calibration errors applied to the true one).
        target: the target (its point set, for feature choices such as triangles).
        uv_star: (N, 2) pixels of the reference image, taken by the true camera at the goal.
        depth_star: (N,) nominal depths of the points at the goal (depth errors applied),
            in the nominal camera's convention (``camera.depth``).
        max_twist: (6,) twist of a unit action (m/s, rad/s).
        zoom: the lens of a zoom env, else None.
        dt: duration of a step, seconds.
        focal0: the true focal length at the start of the episode, at which the reference
            image was taken (a zoom env changes the focal during the episode; a zoom
            encoder tells the controller the ratio f / focal0).
    """

    camera: Camera
    target: Target
    uv_star: np.ndarray
    depth_star: np.ndarray
    max_twist: np.ndarray
    zoom: ZoomLens | None = None
    dt: float = 1.0 / 30.0
    focal0: float = 0.0


class ErrorModel:
    """The per-episode calibration and depth errors of the nominal model.

    A thin env-side layer over ``vsgym.errors`` (the one error model of the suite, with the
    robustness module's conventions): ``focal`` f_hat = f (1 + e); ``pp`` u0 and v0
    shifted by e px (drawn apart); ``xi`` xi_hat = xi + e (fisheye, clipped at 0);
    ``depth`` Z_hat_i = Z_i (1 + e_i) per point. Each error is drawn uniformly in +-range
    per episode by ``ErrorRanges.sample``, in the order of ``ERROR_NAMES``.

    It also holds the ranges of the *true* system's variation (``true_system``, drawn by
    ``vsgym.envs.plant.TrueSystemVariation`` before the nominal model): the nominal model
    is then drawn on the documented nominal camera, not on the episode's true one.

    Args:
        focal, pp, xi, depth: half-ranges (relative, px, absolute, relative).
        true_system: ``vsgym.errors.TrueSystemRanges``, a dict of its fields, or None
            (no variation).

    Raises:
        ValueError: a negative range, or a relative range >= 1.
    """

    def __init__(
        self,
        focal: float = 0.0,
        pp: float = 0.0,
        xi: float = 0.0,
        depth: float = 0.0,
        *,
        true_system: Any = None,
    ) -> None:
        self.ranges = ErrorRanges(focal=focal, pp=pp, xi=xi, depth=depth)
        self.true_system = TrueSystemRanges.coerce(true_system)

    def check_fixed(self, errors: Any, n_points: int, camera: Camera) -> ModelError:
        """Check signed errors that replace an episode's draws (``options["errors"]``).

        Raises:
            TypeError: ``errors`` is not a dict.
            ValueError: an unknown name, a value out of range, per-point depth errors of
                the wrong count, or an xi error for a camera without xi.
        """
        if not isinstance(errors, dict):
            raise TypeError(f"options['errors'] must be a dict, got {type(errors).__name__}")
        fixed = ModelError.from_dict(errors)  # names and values checked there
        if isinstance(fixed.depth, tuple) and len(fixed.depth) != n_points:
            raise ValueError(
                f"depth errors: one per point ({n_points}) or one for all, got {len(fixed.depth)}"
            )
        if fixed.xi is not None and not hasattr(camera, "xi"):
            raise ValueError(
                f"an xi error needs a camera with xi (the fisheye), got a {type(camera).__name__}"
            )
        return fixed

    def draw(
        self,
        rng: np.random.Generator,
        camera: Camera,
        X_star: np.ndarray,
        fixed: ModelError | None = None,
    ) -> tuple[Camera, np.ndarray]:
        """The episode's nominal camera (no lens) and nominal depths of ``X_star`` (N, 3).

        Every error is drawn, even a ``fixed`` one, in the order of the random case, so
        that fixed errors leave the rest of a seed's episode unchanged.
        """
        error = self.ranges.sample(rng, len(X_star), xi=hasattr(camera, "xi"))
        if fixed is not None:
            error = error.with_fixed(fixed)
        model = error.nominal_camera(camera, clip_xi=True)
        return model, error.nominal_depths(model.depth(X_star))


@dataclass
class StepState:
    """What a task sees after a step: the camera, its measurement, the step count.

    ``previous_error`` is the feature error of the measurement before this step (at reset,
    or after the previous step): the progress reward reads it.
    """

    T_wc: Pose
    measurement: Measurement
    uv_star: np.ndarray
    sensor: EyeInHandCamera
    steps: int
    joint_limit: bool
    previous_error: float = 0.0


@dataclass
class Outcome:
    """A task's verdict on a step: reward terms, end reason, episode end, extra info."""

    terms: dict[str, float]
    reason: str | None
    terminated: bool
    truncated: bool
    pose_errors: tuple[float, float]
    feature_error: float
    info: dict[str, Any] = field(default_factory=dict)


def feature_error(
    uv: np.ndarray,
    visible: np.ndarray,
    uv_star: np.ndarray,
    camera,
    reference_focal: float | None = None,
) -> float:
    """Mean distance of the visible points to the reference, in image sizes (2 if none).

    With ``reference_focal`` (a zoom camera; the focal of the reference image), the
    current pixels are first rescaled about the principal point to that focal: zooming
    scales the image as an approach does, so without it a zoom plus a wrong distance
    would match the reference image far from the goal pose.
    """
    n_visible = np.count_nonzero(visible)
    if n_visible == 0:
        return 2.0
    if reference_focal is not None and camera.f != reference_focal:
        centre = np.array([camera.u0, camera.v0])
        uv = centre + (uv - centre) * (reference_focal / camera.f)
    size = camera._image_size
    if n_visible == visible.size:  # the common case: no masks
        r = (uv - uv_star) / size
    else:
        r = (uv[visible] - uv_star[visible]) / size
    # np.mean(np.linalg.norm(r, axis=-1)), the same sums without their Python wrappers
    return float(np.add.reduce(np.sqrt(np.add.reduce(r * r, axis=-1))) / len(r))


def progress_potential(error):
    """``-PROGRESS_SCALE * log(error + PROGRESS_FLOOR)``: the potential of the progress reward.

    On a log scale, halving the feature error pays the same near the goal as far from it:
    the last millimetres, which decide success at tight tolerances, are paid for as much
    as the first centimetres. Works on arrays.
    """
    return -PROGRESS_SCALE * np.log(np.asarray(error) + PROGRESS_FLOOR)


PROGRESS_RANGE = float(progress_potential(0.0) - progress_potential(MAX_FEATURE_ERROR))
"""The most the progress can sum to over any stretch of an episode (about 22.8)."""
SUCCESS_REWARD = SUCCESS_MARGIN + PROGRESS_RANGE
"""Reward of a success (about 32.8): more than the progress of any other episode from the
same start can make up, so that a success outranks an episode cut at the horizon."""


def failure_cost(steps_left, failure_penalty: float = 10.0):
    """What a failure costs with ``steps_left`` steps to the horizon (scalar or array).

    ``failure_penalty + PROGRESS_RANGE + TIME_COST * steps_left``: more than the progress
    reward can ever give back plus the time cost of carrying on to the horizon, so that
    ending an episode on a failure always returns less than any way of carrying on
    without failing (holding still included).
    """
    return failure_penalty + PROGRESS_RANGE + TIME_COST * np.asarray(steps_left)


def servo_reward(previous_error, error, success, failed, steps_left, failure_penalty=10.0):
    """The servo tasks' reward terms; works on scalars and on arrays (a batch of envs).

    Potential-based progress shaping (Ng, Harada and Russell, 1999) with the potential
    ``progress_potential`` (a log of the feature error), a time cost, a success reward and
    a failure cost:

    - ``progress``: ``progress_potential(error) - progress_potential(previous_error)``;
      over an episode it sums to the potential's change, whatever the path, so it cannot
      be farmed;
    - ``time``: ``-TIME_COST`` per step;
    - ``success``: ``+SUCCESS_REWARD`` on success (about 32.8);
    - ``failure``: ``-failure_cost(steps_left, failure_penalty)`` on a lost point or a joint
      limit (the episode ends there).

    **The reward contract**: from the same start, every episode that ends in success returns
    at least ``SUCCESS_MARGIN`` more than every episode that fails (a lost point, a joint
    limit, or the horizon reached without success), and quitting never pays. The progress
    of two episodes from one start differs by at most ``PROGRESS_RANGE`` (the potentials of
    their last errors); a success adds ``SUCCESS_REWARD`` = ``SUCCESS_MARGIN +
    PROGRESS_RANGE`` and pays the time cost of at most ``horizon`` steps, as much as an
    episode cut at the horizon pays, while a lost point or a joint limit at step t costs
    ``failure_cost(horizon - t)``, which holds the time cost of the steps left and more than
    carrying on without failing could ever lose.

    (A linear potential, 10 or 100 x the feature error, gave PPO 0 % success in 300k
    steps on ``PinholeServo-v0``; this one 50/50 held-out episodes.)

    Args:
        previous_error: feature error before the step (image sizes).
        error: feature error after the step.
        success: the step's success verdict (bool or bool array).
        failed: the step's failure verdict (a lost point, a joint limit).
        steps_left: steps from this one to the horizon.
        failure_penalty: the part of the failure cost above the bound.

    Returns:
        A dict of the terms (floats, or arrays for array inputs).
    """
    args = (previous_error, error, success, failed, steps_left)
    if not any(isinstance(x, np.ndarray) and x.ndim for x in args):
        # one env: plain floats (the array path below costs ~25 us, a sixth of a step;
        # np.ndim on each argument cost another ~20 us)
        floor = PROGRESS_FLOOR
        return {
            "progress": PROGRESS_SCALE
            * (math.log(previous_error + floor) - math.log(error + floor)),
            "time": -TIME_COST,
            "success": SUCCESS_REWARD if success else 0.0,
            "failure": -float(failure_cost(steps_left, failure_penalty)) if failed else 0.0,
        }
    success, failed = np.asarray(success), np.asarray(failed)
    terms = {
        "progress": progress_potential(error) - progress_potential(previous_error),
        "time": np.full(np.shape(success), -TIME_COST),
        "success": np.where(success, SUCCESS_REWARD, 0.0),
        "failure": np.where(failed, -failure_cost(steps_left, failure_penalty), 0.0),
    }
    return terms


class ServoTask:
    """Return to the goal pose in front of a static target (the servo envs' task).

    Args:
        target: a name of ``vsgym.targets.TARGET_NAMES``.
        target_scale: scale of the papers' point sets (they are 1 m away at the goal).
        disc_radius: radius of the target's discs, m (default 25 mm, 6 mm for malis7,
            times ``target_scale`` / 0.3).
        difficulty: scale of the random start displacement.
        errors: the error model of the nominal model.
        success_translation, success_rotation: success tolerances (m, deg).
        failure_penalty: what a lost point or a joint limit costs beyond the bound of
            ``failure_cost`` (which makes quitting never pay).
        reference: "measured" (the reference image measured as the features are) or
            "exact" (the exact projection at the goal, whatever the feature source).
        horizon: steps per episode (the episode is truncated there; the failure cost
            counts the steps left to it).
        start_rotation: largest start rotation (tilt about x, tilt about y, roll about
            the optical axis), deg, times ``difficulty``.
        target_scale_range: (lo, hi): the target's scale (points and discs) drawn per
            episode from the env's generator, uniformly among ``TARGET_SCALE_LEVELS``
            evenly spaced values from lo to hi (None: ``target_scale``).
        goal_distance_range: (lo, hi), m: the mean depth of the points at the goal drawn
            uniformly per episode (None: that of the scaled set, 0.295 m for malis7 at
            0.3); the camera's goal pose stays, the target moves along its axis.
    """

    def __init__(
        self,
        target: str = "square",
        *,
        target_scale: float = 0.3,
        disc_radius: float | None = None,
        difficulty: float = 1.0,
        errors: ErrorModel | None = None,
        success_translation: float = 0.002,
        success_rotation: float = 0.5,
        failure_penalty: float = 10.0,
        reference: str = "measured",
        horizon: int = 300,
        start_rotation: tuple[float, float, float] = (10.0, 10.0, 30.0),
        target_scale_range: tuple[float, float] | None = None,
        goal_distance_range: tuple[float, float] | None = None,
    ) -> None:
        choice("target", target, TARGET_NAMES)
        self.reference = choice("reference", reference, ("measured", "exact"))
        self.difficulty = finite_scalar("difficulty", difficulty, nonneg=True)
        self.errors = errors or ErrorModel()
        self.success_translation = finite_scalar(
            "success_translation", success_translation, positive=True
        )
        self.success_rotation = np.deg2rad(
            finite_scalar("success_rotation", success_rotation, positive=True)
        )
        self.failure_penalty = finite_scalar("failure_penalty", failure_penalty, nonneg=True)
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon <= 0:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.horizon = int(horizon)
        rot = np.asarray(start_rotation, dtype=float)
        if rot.shape != (3,) or not np.all(np.isfinite(rot)) or np.any(rot < 0):
            raise ValueError(
                f"start_rotation must be three non-negative angles (deg), got {start_rotation!r}"
            )
        self.start_rotation = np.deg2rad(rot)
        self.target_scale = finite_scalar("target_scale", target_scale, positive=True)
        self._base = get_target(target)
        # the radius at ``target_scale``; a per-episode scale scales it with the points
        self._disc_radius = (
            finite_scalar("disc_radius", disc_radius, positive=True)
            if disc_radius is not None
            else (0.025 if target != "malis7" else 0.006) * self.target_scale / 0.3
        )
        self.target_scale_range = _range("target_scale_range", target_scale_range)
        self.goal_distance_range = _range("goal_distance_range", goal_distance_range)
        self.T_wc_goal0 = make_pose(LOOK_DOWN, list(GOAL_POSITION))
        self._goal_inverse = invert(self.T_wc_goal0)  # the static goal's, once
        self._set_geometry(self.target_scale, None)

    def _set_geometry(self, scale: float, distance: float | None) -> None:
        """The target at ``scale`` (points and discs), ``distance`` m in front of the goal.

        ``distance``: mean depth of the points in the goal camera (None: the papers' set
        scaled, as at ``target_scale``); the camera's goal pose never changes, the target
        is placed in front of it.
        """
        base = self._base
        desired = base.desired_pose.copy()
        desired[:3, 3] *= scale
        points = base.points * scale
        if distance is not None:  # move the camera back along its axis (target frame z)
            desired[2, 3] = float(np.mean(points[:, 2])) - distance
        self.target = Target(base.name, points, desired, base.source)
        self.T_wt0 = self.T_wc_goal0 @ invert(self.target.desired_pose)
        # (the default scale keeps the radius exactly: x * s / s may differ from x)
        r = self._disc_radius
        self.disc_radius = r if scale == self.target_scale else r * scale / self.target_scale

    @property
    def goal_distance(self) -> float:
        """Mean depth of the target points in the goal camera now, m."""
        X = transform_points(invert(self.target.desired_pose), self.target.points)
        return float(np.mean(X[:, 2]))

    def draw_episode(self, rng: np.random.Generator, world: World) -> bool:
        """Draw the episode's target size and distance (``*_range``) and place the target.

        Draws nothing (and keeps the generator's stream) without a range. Returns whether
        the target changed, i.e. whether the reference image must be taken again.
        """
        if self.target_scale_range is None and self.goal_distance_range is None:
            return False
        scale = self.target_scale
        if self.target_scale_range is not None:
            lo, hi = self.target_scale_range
            level = int(rng.integers(TARGET_SCALE_LEVELS))
            scale = lo + (hi - lo) * level / (TARGET_SCALE_LEVELS - 1)
        distance = None
        if self.goal_distance_range is not None:
            distance = float(rng.uniform(*self.goal_distance_range))
        self._set_geometry(scale, distance)
        self.place(world)
        return True

    @property
    def n_points(self) -> int:
        """Number of target points."""
        return self.target.n_points

    def goal_pose(self) -> Pose:
        """The camera's goal pose T_wc now (static here: ``T_wc_goal0``)."""
        return self.T_wc_goal0

    def pose_errors(self, T_wc: Pose) -> tuple[float, float]:
        """``pose_error(T_wc, goal_pose())``: metres and radians from the goal now."""
        return relative_pose_error(self._goal_inverse @ T_wc)

    # --- an episode ------------------------------------------------------------------------
    def place(self, world: World) -> None:
        """Put the target body into the world at its start pose (once per env)."""
        world.set_target(
            self.target, self.T_wt0, disc_radius=self.disc_radius, board=self.target.coplanar
        )

    def reset(self, world: World) -> None:
        """Put the target back at its start pose (a static target never left it)."""

    def draw_model(
        self,
        rng: np.random.Generator,
        camera0: Camera,
        uv_star: np.ndarray,
        max_twist: np.ndarray,
        dt: float,
        fixed: ModelError | None = None,
    ) -> EpisodeModel:
        """The episode's nominal model: errors drawn (or ``fixed``) on the true camera."""
        X_star = transform_points(invert(self.target.desired_pose), self.target.points)
        camera, depth = self.errors.draw(rng, camera0, X_star, fixed)
        return EpisodeModel(
            camera, self.target, uv_star.copy(), depth, max_twist, camera0.zoom, dt, camera0.f
        )

    def sample_start(self, rng: np.random.Generator, sensor: EyeInHandCamera, robot, q_goal):
        """Joint angles of a start pose: the goal displaced at random, in view and reachable.

        Translation normal with std 0.05 m x ``difficulty``; rotation vector uniform in
        +-``start_rotation`` x ``difficulty`` (tilt, tilt, roll; default (10, 10, 30) deg);
        redrawn until every point is visible through ``sensor.camera`` and the arm
        reaches it. The candidates are drawn and screened a chunk at a time and the
        generator is left just after the accepted one: the stream of one draw at a time.

        Raises:
            RuntimeError: no such pose in 200 draws.
        """
        goal = self.goal_pose()
        X_w = sensor.points_in_world()
        camera = sensor.camera
        for first in range(0, START_TRIES, START_CHUNK):
            state, U, Z = draw_start_candidates(rng, min(START_CHUNK, START_TRIES - first))
            rvs, ts, R, p = self.start_candidates(U, Z)
            # most draws fail: a cheap batched test first, the exact one where it cannot reject
            X = (X_w - p[:, None]) @ R
            for k in np.flatnonzero(~_out_of_view(camera, X)):
                T = goal @ pose_from_rotvec(rvs[k], ts[k])
                if not camera.visible(sensor.points_in_camera(T)).all():
                    continue
                q, err = robot.inverse_kinematics(T, q_goal)
                if err < 1e-5:
                    rewind_start_draws(rng, state, k + 1)
                    return q
        raise RuntimeError(
            f"no reachable start pose with the target in view in {START_TRIES} draws"
        )

    def start_candidates(self, U: np.ndarray, Z: np.ndarray):
        """The start poses of candidate draws (``draw_start_candidates``' U, Z, (M, 3) each).

        Returns:
            The rotation vectors ``uniform(-1, 1) * start_rotation * difficulty`` and the
            translations ``normal(0, 0.05 * difficulty)`` (M, 3) of ``sample_start`` (the
            operations of ``Generator.uniform`` and ``.normal`` on these draws), and the
            cameras' rotations (M, 3, 3) and positions (M, 3) in the world: ``goal @
            pose_from_rotvec(rv, t)`` to rounding.
        """
        d, goal = self.difficulty, self.goal_pose()
        rv = (-1.0 + 2.0 * U) * self.start_rotation * d
        t = 0.0 + (0.05 * d) * Z
        R = goal[:3, :3] @ Rotation.from_rotvec(rv).as_matrix()
        return rv, t, R, goal[:3, 3] + t @ goal[:3, :3].T

    def start(self, rng: np.random.Generator) -> None:
        """Draw what else the episode needs, once the start pose is set (nothing here)."""

    def advance(self, dt: float, world: World) -> None:
        """Move the scene by ``dt`` seconds before the next measurement (a static target)."""

    # --- reward and success -------------------------------------------------------------------
    def start_info(self, state: StepState) -> dict[str, Any]:
        """Extra ``info`` entries at reset (none here)."""
        return {}

    def evaluate(self, state: StepState) -> Outcome:
        """Reward terms, end reason and episode end after a step (see ``ServoEnv``)."""
        m = state.measurement
        t_err, r_err = self.pose_errors(state.T_wc)
        success = bool(t_err < self.success_translation and r_err < self.success_rotation)
        lost = not all_true(m.visible)
        reason = (
            "success"
            if success
            else "lost_features"
            if lost
            else "joint_limit"
            if state.joint_limit
            else None
        )
        feat_err = feature_error(
            m.uv, m.visible, state.uv_star, state.sensor.camera, state.sensor.camera0.f
        )
        failed = reason in ("lost_features", "joint_limit")
        terms = self.reward(state, feat_err, success, failed)
        ended = reason is not None
        truncated = not ended and state.steps >= self.horizon
        return Outcome(terms, reason, ended, truncated, (t_err, r_err), feat_err)

    def reward(self, state: StepState, error: float, success: bool, failed: bool):
        """The reward terms of a step (``servo_reward``, this task's horizon and penalty)."""
        return servo_reward(
            state.previous_error,
            error,
            success,
            failed,
            self.horizon - state.steps,
            self.failure_penalty,
        )


class MovingTargetTask(ServoTask):
    """Track the goal in front of a target that moves on a smooth random trajectory.

    The target translates in the horizontal plane of the world: its velocity follows a
    goal velocity (speed uniform in [0.3, 1] x ``speed``, random direction) with an
    acceleration of at most ``acceleration``; the goal velocity changes direction at
    random, on average every ``turn_time`` s, and points back to the start once the
    target is ``radius`` away. So speed <= ``speed`` and acceleration <= ``acceleration``
    at every step. The trajectory is drawn from its own stream, seeded by the episode's
    generator once the start pose is drawn. The goal pose moves with the target.

    **Success** (and +10), at step ``horizon``: every point visible and the camera within
    the success tolerances of the moving goal; the episode ends there (terminated: the
    verdict and its reward belong to the last step, nothing follows to bootstrap on). A
    lost point or a joint limit ends it earlier (terminated, ``failure_cost``). Reward
    terms: ``servo_reward``, the progress measured against the moving reference.

    Args:
        speed: largest target speed, m/s.
        acceleration: largest target acceleration, m/s^2.
        turn_time: mean time between direction changes, s.
        radius: largest distance of the target from its start, m.
        **kwargs: as for ``ServoTask`` (``horizon``: the step at which success is judged).
    """

    def __init__(
        self,
        *,
        speed: float = 0.02,
        acceleration: float = 0.05,
        turn_time: float = 2.0,
        radius: float = 0.08,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.speed = finite_scalar("target_speed", speed, positive=True)
        self.acceleration = finite_scalar("target_acceleration", acceleration, positive=True)
        self.turn_time = finite_scalar("target_turn_time", turn_time, positive=True)
        self.radius = finite_scalar("target_radius", radius, positive=True)
        self.offset = np.zeros(3)
        self.velocity = np.zeros(3)
        self._goal_velocity = np.zeros(3)
        self._rng = np.random.default_rng(0)

    def goal_pose(self) -> Pose:
        """The camera's goal pose T_wc now: the start goal moved with the target."""
        T = self.T_wc_goal0.copy()
        T[:3, 3] += self.offset
        return T

    def pose_errors(self, T_wc: Pose) -> tuple[float, float]:
        """``pose_error(T_wc, goal_pose())``: metres and radians from the moving goal now."""
        return pose_error(T_wc, self.goal_pose())

    def target_pose(self) -> Pose:
        """The target's pose T_wt now."""
        T = self.T_wt0.copy()
        T[:3, 3] += self.offset
        return T

    def reset(self, world: World) -> None:
        """Put the target back at its start pose, at rest."""
        self.offset = np.zeros(3)
        self.velocity = np.zeros(3)
        world.move_target(self.T_wt0)

    def start(self, rng: np.random.Generator) -> None:
        """Seed the trajectory from the episode's generator and draw its first heading."""
        self._rng = np.random.default_rng(rng.integers(2**63))
        self._goal_velocity = self._heading()

    def _heading(self) -> np.ndarray:
        a = self._rng.uniform(0.0, 2 * np.pi)
        return self._rng.uniform(0.3, 1.0) * self.speed * np.array([np.cos(a), np.sin(a), 0.0])

    def advance(self, dt: float, world: World) -> None:
        """Move the target by one step of its trajectory."""
        if self._rng.random() < dt / self.turn_time:
            self._goal_velocity = self._heading()
        dist = np.linalg.norm(self.offset)
        if dist > self.radius:  # head back towards the start
            self._goal_velocity = -self.offset / dist * self.speed
        dv = self._goal_velocity - self.velocity
        step = self.acceleration * dt
        norm = np.linalg.norm(dv)
        if norm > step:
            dv *= step / norm
        self.velocity = self.velocity + dv
        self.offset = self.offset + self.velocity * dt
        world.move_target(self.target_pose())

    def evaluate(self, state: StepState) -> Outcome:
        """Tracking: failure ends the episode, success is judged at the horizon."""
        m = state.measurement
        t_err, r_err = self.pose_errors(state.T_wc)
        lost = not all_true(m.visible)
        at_horizon = state.steps >= self.horizon
        within = t_err < self.success_translation and r_err < self.success_rotation
        success = bool(at_horizon and within and not lost and not state.joint_limit)
        reason = (
            "lost_features"
            if lost
            else "joint_limit"
            if state.joint_limit
            else "success"
            if success
            else None
        )
        feat_err = feature_error(
            m.uv, m.visible, state.uv_star, state.sensor.camera, state.sensor.camera0.f
        )
        failed = reason in ("lost_features", "joint_limit")
        terms = self.reward(state, feat_err, success, failed)
        info = {
            "target_offset_m": self.offset.copy(),
            "target_speed": float(np.linalg.norm(self.velocity)),
        }
        return Outcome(terms, reason, failed or at_horizon, False, (t_err, r_err), feat_err, info)

    def start_info(self, state: StepState) -> dict[str, Any]:
        """The target's offset and speed at reset (zero)."""
        return {"target_offset_m": self.offset.copy(), "target_speed": 0.0}


_STATIC_DEFAULTS = {"target_acceleration": 0.05, "target_turn_time": 2.0}


def target_motion(args: dict[str, Any]) -> dict[str, float] | None:
    """``MovingTargetTask``'s arguments from an env's ``target_*`` ones; None: a static target.

    Raises:
        ValueError: a negative ``target_speed``, or trajectory settings for a static target
            (they would be ignored).
    """
    if finite_scalar("target_speed", args["target_speed"], nonneg=True) > 0:
        return {
            "speed": args["target_speed"],
            "acceleration": args["target_acceleration"],
            "turn_time": args["target_turn_time"],
        }
    for name, default in _STATIC_DEFAULTS.items():
        if args[name] != default:
            raise ValueError(f"{name}={args[name]!r} needs a moving target (target_speed > 0)")
    return None


def _range(name: str, value) -> tuple[float, float] | None:
    """A (lo, hi) range of positive floats with lo <= hi, or None."""
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be a (lo, hi) pair of numbers or None, got {value!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"{name} must satisfy 0 < lo <= hi (finite), got {value!r}")
    return lo, hi


def vertex_depth_errors(rng: np.random.Generator, depth_error: float, n_points: int) -> np.ndarray:
    """Depth errors e s_i: e uniform in [0, ``depth_error``], s_i a random sign per point.

    The depth-distribution errors of the robustness module (Z_hat_i = Z_i (1 + e d_i) with
    max |d_i| = 1), whose worst direction is a vertex of the box.
    """
    return rng.uniform(0.0, depth_error) * rng.choice((-1.0, 1.0), n_points)


def draw_start_candidates(
    rng: np.random.Generator, n: int, out: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[dict, np.ndarray, np.ndarray]:
    """``n`` start candidates' draws in ``ServoTask.sample_start``'s order.

    Per candidate, three uniform [0, 1) draws (its rotation vector) then three standard
    normal ones (its translation), in ``out`` ((n, 3), (n, 3)) or new arrays.

    Returns:
        The generator's state before the draws (for ``rewind_start_draws``), U and Z.
    """
    U, Z = out if out is not None else (np.empty((n, 3)), np.empty((n, 3)))
    state = rng.bit_generator.state
    uniform, normal = rng.random, rng.standard_normal
    for u, z in zip(U, Z):
        uniform(out=u)
        normal(out=z)
    return state, U, Z


def rewind_start_draws(rng: np.random.Generator, state: dict, n: int) -> None:
    """Put ``rng`` back to just after the ``n``-th candidate drawn from ``state``."""
    rng.bit_generator.state = state
    for _ in range(n):
        rng.random(3)
        rng.standard_normal(3)


START_TRIES = 200
"""Start candidates a reset draws at most."""
START_CHUNK = 16
"""Start candidates screened at once (about one is accepted in 16 on the default envs)."""


def _out_of_view(camera: Camera, X: np.ndarray) -> np.ndarray:
    """Whether a point of ``X`` (camera frame, (..., N, 3)) is out of view for sure (...).

    Sure: 1 cm or more in front of the camera and over a pixel outside the image, which
    rounding errors of 1e-15 m cannot bring in (they move such a pixel by 1e-8 px).
    """
    uv, valid = camera.project(X)
    with np.errstate(invalid="ignore"):
        out = (uv < -1.0) | (uv > camera._image_size + 1.0)
    return (valid & (X[..., 2] > 0.01) & out.any(axis=-1)).any(axis=-1)
