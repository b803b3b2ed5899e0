"""Free-flying camera simulator: exact SE(3) integration of camera twists, batched over runs.

It replaces the robot and the physics engine by the exact motion of a camera that
executes the commanded twist, which is what the papers' simulation studies assume.
State: the poses T_tc (camera in the target frame) of B independent runs; one call to
``step`` advances all of them, so a study of hundreds of runs is one vectorised loop.

``run_servo`` closes the loop with any controller that maps image points to a twist.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vsgym._checks import finite_scalar, float_array, positive_int
from vsgym._types import BoolArray, FloatArray, Pixels, Pose, Twist
from vsgym.cameras import Camera
from vsgym.geometry import (
    integrate_twist,
    invert,
    pose_error,
    pose_from_rotvec,
    relative_pose_error,
    transform_points,
)
from vsgym.targets import Target

__all__ = [
    "FreeCamera",
    "Controller",
    "ZoomControl",
    "ServoResult",
    "STATUSES",
    "run_servo",
    "random_start_poses",
]

STATUSES: tuple[str, ...] = ("converged", "local_minimum", "diverged", "max_iter")
"""How a run ends: at the goal; stalled away from it; lost (points left the model's
domain, non-finite or runaway velocity); or still moving at the iteration limit."""
_CONVERGED, _LOCAL_MINIMUM, _DIVERGED, _MAX_ITER = range(4)


class FreeCamera:
    """Batched free-flying cameras.

    Args:
        poses: (B, 4, 4) or (4, 4) camera poses T_tc in the target frame.
    """

    def __init__(self, poses: Pose) -> None:
        poses = float_array("poses", poses, (4, 4))
        self.poses = np.array(poses.reshape(-1, 4, 4))

    @property
    def n_runs(self) -> int:
        """Number of cameras B."""
        return len(self.poses)

    def points_in_camera(self, points: FloatArray, runs: BoolArray | None = None) -> FloatArray:
        """Target-frame points (N, 3) expressed in each camera frame: (B, N, 3)."""
        poses = self.poses if runs is None else self.poses[runs]
        return transform_points(invert(poses), np.asarray(points, dtype=float))

    def step(self, twist: Twist, dt: float = 1.0, runs: BoolArray | None = None) -> None:
        """Move the cameras by the body-frame twists (B', 6) during ``dt``: T <- T exp(dt V).

        Args:
            twist: one twist per selected run, (v, omega) in each camera frame.
            dt: duration of the step.
            runs: optional boolean mask (B,) of the runs to move; the others stay.
        """
        twist = float_array("twist", twist, (6,))
        idx = slice(None) if runs is None else runs
        self.poses[idx] = integrate_twist(self.poses[idx], twist, dt)


class Controller(Protocol):
    """What ``run_servo`` needs: a twist from the current image points."""

    def twist(
        self, uv: Pixels, true_depth: FloatArray | None = None, runs: np.ndarray | None = None
    ) -> tuple[Twist, FloatArray]:
        """(B', N, 2) pixels of the runs ``runs`` -> (B', 6) camera twists, (B', k) errors."""
        ...


class ZoomControl(Protocol):
    """What ``run_servo(zoom=...)`` needs: the true camera's next focal length, per run."""

    def __call__(self, uv: Pixels, focal: FloatArray, dt: float) -> FloatArray:
        """(B', N, 2) pixels seen at focal lengths (B',) px -> focal lengths (B',) after dt."""
        ...


def _refocus(camera: Camera, uv: Pixels, focal: FloatArray) -> Pixels:
    """Pixels of ``camera`` seen with focal lengths ``focal`` (B,): p - p0 scales with f (eq. 3)."""
    pp = np.array([camera.u0, camera.v0])
    return pp + (focal / camera.f)[:, None, None] * (uv - pp)


@dataclass
class ServoResult:
    """Outcome of ``run_servo`` for B runs; trajectories are (T+1, B, ...), NaN after a run ends.

    Attributes:
        status: (B,) one of ``STATUSES``.
        iterations: (B,) control iterations executed.
        final_poses: (B, 4, 4) final camera poses T_tc.
        translation_error: (B,) final |t| to the desired pose, metres.
        rotation_error: (B,) final rotation angle to the desired pose, radians.
        uv, errors, twists, pose_errors: recorded trajectories (None unless ``record``):
            pixels (T+1, B, N, 2), feature errors (T, B, k), twists (T, B, 6),
            translation and rotation errors (T+1, B, 2).
        focal, final_focal: with a ``zoom``, the true focal length per frame (T+1, B)
            (None unless ``record``) and at the end (B,), pixels; None without zoom.
    """

    status: np.ndarray
    iterations: np.ndarray
    final_poses: Pose
    translation_error: FloatArray
    rotation_error: FloatArray
    uv: FloatArray | None = None
    errors: FloatArray | None = None
    twists: FloatArray | None = None
    pose_errors: FloatArray | None = None
    dt: float = 1.0
    extra: dict = field(default_factory=dict)
    focal: FloatArray | None = None
    final_focal: FloatArray | None = None

    @property
    def converged(self) -> BoolArray:
        """(B,) whether each run reached the desired pose."""
        return self.status == "converged"


class _NoiseSource:
    """``run_servo``'s pixel noise: one generator, or one per run (see ``rng``)."""

    def __init__(self, rng, n_runs: int, std: float) -> None:
        if isinstance(rng, np.random.Generator):
            self.generators, self.owner = [rng], None
        else:
            rngs = list(rng) if isinstance(rng, Sequence) else None
            if (
                rngs is None
                or len(rngs) != n_runs
                or not all(isinstance(g, np.random.Generator) for g in rngs)
            ):
                raise TypeError(
                    "pixel_noise > 0 needs rng, a numpy.random.Generator or a sequence of "
                    f"one per run ({n_runs})"
                )
            first = {}  # distinct generators, by their first run
            self.owner = np.array([first.setdefault(id(g), len(first)) for g in rngs])
            self.generators = list({id(g): g for g in rngs}.values())
        self.std = std

    def draw(self, ids: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """Noise of the runs ``ids`` (ascending), ``shape`` (len(ids), N, 2)."""
        if self.owner is None:
            return self.generators[0].normal(0.0, self.std, size=shape)
        out = np.empty(shape)
        owner = self.owner[ids]
        for k in np.unique(owner):
            mine = owner == k
            size = (int(mine.sum()),) + shape[1:]
            out[mine] = self.generators[k].normal(0.0, self.std, size=size)
        return out


def run_servo(
    controller: Controller,
    camera: Camera,
    target: Target,
    start_poses: Pose,
    *,
    desired_pose: Pose | None = None,
    max_iter: int = 1000,
    dt: float = 1.0,
    pixel_noise: float = 0.0,
    rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    tol_translation: float = 1e-3,
    tol_rotation: float = np.deg2rad(0.1),
    stall_speed: float = 1e-7,
    stall_window: int = 100,
    max_speed: float = 1e3,
    record: bool = True,
    zoom: ZoomControl | None = None,
) -> ServoResult:
    """Servo B free-flying cameras on ``target`` with ``controller`` until each run ends.

    At every iteration the true ``camera`` images the target (plus Gaussian pixel
    noise of std ``pixel_noise``), the controller returns a twist, and the camera
    executes it for ``dt``. A run ends when the camera is within ``tol_translation``
    (m) and ``tol_rotation`` (rad) of ``desired_pose`` (converged); when the twist
    norm falls below ``stall_speed`` away from it, or the feature error has not
    improved by 1 % in ``stall_window`` iterations while the camera is 100 tolerances
    or more away (local minimum: the second test catches minima under noise); when a point
    leaves the camera model's domain or the twist is non-finite or above
    ``max_speed`` (diverged); or after ``max_iter`` iterations (max_iter).

    Args:
        controller: maps (B, N, 2) pixels and true depths to twists.
        camera: the true camera (the controller may hold a different nominal one).
        target: the observed point set.
        start_poses: (B, 4, 4) or (4, 4) initial camera poses T_tc.
        desired_pose: (4, 4) goal pose T_tc, or (B, 4, 4) one per run; default
            ``target.desired_pose``.
        max_iter: iteration limit.
        dt: duration of one control iteration (the twist is applied for dt).
        pixel_noise: std of the Gaussian noise added to the measured pixels.
        rng: the noise's random generator, required when ``pixel_noise > 0``; or one
            generator per run, shared by runs or not: at every iteration each generator
            draws the noise of its runs still going, in run order (generators in the
            order of their first run), so that batches servoed together get the noise
            they would get servoed apart.
        tol_translation: convergence tolerance on the translation, metres.
        tol_rotation: convergence tolerance on the rotation angle, radians.
        stall_speed: twist norm under which a run away from the goal has stalled.
        stall_window: iterations without progress of the error that make a stall.
        max_speed: twist norm above which a run has diverged.
        record: keep per-iteration trajectories (memory grows with B * max_iter).
        zoom: optional zoom law; after each control iteration it returns the true
            camera's focal length per run for the next frame (starting at ``camera.f``),
            so the intrinsics change while servoing (Malis 2003, sec. 7).
    """
    sim = FreeCamera(start_poses)
    B, N = sim.n_runs, target.n_points
    max_iter = positive_int("max_iter", max_iter)
    dt = finite_scalar("dt", dt, positive=True)
    pixel_noise = finite_scalar("pixel_noise", pixel_noise, nonneg=True)
    noise = None if pixel_noise == 0 else _NoiseSource(rng, B, pixel_noise)
    goal = target.desired_pose if desired_pose is None else desired_pose
    goal = np.broadcast_to(float_array("desired_pose", goal, (4, 4)), (B, 4, 4))

    # The loop works on the runs still going only (ascending ids): their poses, goals and
    # progress counters are compacted when runs end, instead of masking all B at every
    # iteration; an ended run's pose goes back to sim.poses.
    code = np.full(B, _MAX_ITER)  # index into STATUSES
    iterations = np.zeros(B, dtype=int)
    ids = np.arange(B)
    poses = sim.poses.copy()
    goal_inv = invert(np.ascontiguousarray(goal))  # once, not at every iteration
    best_error = np.full(B, np.inf)  # smallest feature-error norm so far
    since_best = np.zeros(B, dtype=int)  # iterations since it last improved by 1 %
    uv_log, err_log, tw_log, pe_log, f_log = [], [], [], [], []
    focal = np.full(B, camera.f)
    points = np.asarray(target.points, dtype=float)

    def end_runs(ended: np.ndarray, status: int | np.ndarray) -> np.ndarray:
        """Record the runs ``ended`` (a mask of ``ids``) and drop them; the kept mask."""
        nonlocal ids, poses, goal_inv, best_error, since_best
        code[ids[ended]] = status
        sim.poses[ids[ended]] = poses[ended]
        keep = ~ended
        ids, poses, goal_inv = ids[keep], poses[keep], goal_inv[keep]
        best_error, since_best = best_error[keep], since_best[keep]
        return keep

    for it in range(max_iter + 1):
        X = transform_points(invert(poses), points)
        uv, valid = camera.project(X)
        if zoom is not None:
            uv = _refocus(camera, uv, focal[ids])
        t_err, r_err = relative_pose_error(goal_inv @ poses)
        if record:
            frame = np.full((B, N, 2), np.nan)
            frame[ids] = uv
            uv_log.append(frame)
            pe = np.full((B, 2), np.nan)
            pe[ids, 0], pe[ids, 1] = t_err, r_err
            pe_log.append(pe)
            f = np.full(B, np.nan)
            f[ids] = focal[ids]
            f_log.append(f)
        done = (t_err < tol_translation) & (r_err < tol_rotation)
        far = (t_err > 100 * tol_translation) | (r_err > 100 * tol_rotation)
        lost = ~done & ~valid.all(axis=-1)
        ended = done | lost
        if ended.any():
            keep = end_runs(ended, np.where(done, _CONVERGED, _DIVERGED)[ended])
            uv, X, far = uv[keep], X[keep], far[keep]
        if it == max_iter or len(ids) == 0:
            break

        if noise is not None:
            uv = uv + noise.draw(ids, uv.shape)
        twist, err = controller.twist(uv, camera.depth(X), ids)
        speed = np.sqrt(np.add.reduce(twist * twist, axis=-1))  # np.linalg.norm, unwrapped
        bad = ~np.isfinite(speed) | (speed > max_speed)
        e_norm = np.sqrt(np.add.reduce(err * err, axis=-1))
        better = e_norm < 0.99 * best_error
        best_error = np.where(better, e_norm, best_error)
        since_best = np.where(better, 0, since_best + 1)
        stalled = ~bad & ((speed < stall_speed) | ((since_best >= stall_window) & far))
        if record:
            tw = np.full((B, 6), np.nan)
            tw[ids] = twist
            e = np.full((B, err.shape[-1]), np.nan)
            e[ids] = err
            tw_log.append(tw)
            err_log.append(e)
        new_f = None
        if zoom is not None:
            new_f = np.asarray(zoom(uv, focal[ids], dt), dtype=float)
            if new_f.shape != ids.shape or not np.all(np.isfinite(new_f) & (new_f > 0)):
                raise ValueError(f"zoom must return {len(ids)} finite focal lengths > 0")
            lens = camera.zoom
            if lens is not None and not all(lens.contains(f) for f in new_f):
                raise ValueError(f"zoom left the lens range [{lens.f_min}, {lens.f_max}]")
        stopped = bad | stalled
        if stopped.any():
            moving = end_runs(stopped, np.where(bad, _DIVERGED, _LOCAL_MINIMUM)[stopped])
            twist = twist[moving]
            if new_f is not None:
                new_f = new_f[moving]
        poses = integrate_twist(poses, twist, dt)
        if new_f is not None:
            focal[ids] = new_f
        iterations[ids] += 1
    sim.poses[ids] = poses  # the runs that reached the iteration limit
    status = np.asarray(STATUSES)[code]

    t_err, r_err = pose_error(sim.poses, goal)
    result = ServoResult(
        status=status,
        iterations=iterations,
        final_poses=sim.poses,
        translation_error=t_err,
        rotation_error=r_err,
        dt=dt,
    )
    if record:
        result.uv = np.stack(uv_log)
        result.errors = np.stack(err_log) if err_log else np.zeros((0, B, 0))
        result.twists = np.stack(tw_log) if tw_log else np.zeros((0, B, 6))
        result.pose_errors = np.stack(pe_log)
        result.focal = np.stack(f_log) if zoom is not None else None
    if zoom is not None:
        result.final_focal = focal
    return result


def random_start_poses(
    rng: np.random.Generator,
    target: Target,
    camera: Camera,
    n: int = 1,
    *,
    translation_std: float = 0.15,
    max_tilt: float = np.deg2rad(20.0),
    max_roll: float = np.deg2rad(60.0),
    min_depth: float = 0.2,
    max_tries: int = 1000,
) -> Pose:
    """Seeded random initial poses around the target's desired pose, all points in view.

    Each pose is the desired pose displaced by a translation with independent normal
    components (std ``translation_std``, m) and a rotation whose axis-angle has x, y
    components uniform in +-``max_tilt`` and z uniform in +-``max_roll`` (radians,
    camera frame). Draws whose points do not all project into the image, or come
    nearer than ``min_depth``, are rejected; ``max_tries`` draws per pose are allowed.

    Returns:
        (n, 4, 4) camera poses T_tc.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = positive_int("n", n)
    out = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > max_tries * n:
            raise ValueError(
                f"no start pose with every point in view after {tries - 1} draws; "
                "reduce translation_std / max_tilt or use a wider camera"
            )
        t = rng.normal(0.0, translation_std, size=3)
        rv = rng.uniform(-1.0, 1.0, size=3) * np.array([max_tilt, max_tilt, max_roll])
        T = target.desired_pose @ pose_from_rotvec(rv, t)
        X = transform_points(invert(T), target.points)
        if np.all(camera.visible(X)) and np.all(camera.depth(X) > min_depth):
            out.append(T)
    return np.stack(out)
