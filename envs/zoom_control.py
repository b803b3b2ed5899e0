"""Zoom control: the invariant controller positions the camera, the agent drives the zoom.

Section 6 of Malis 2003 leaves zoom control open: zooming out keeps the target in view,
zooming in makes the detected features more precise, and both cannot hold at once.
Because the invariant features do not depend on the intrinsics, the positioning is left
to the invariant controller (nominal intrinsics, never the true focal) and the only
action is the focal rate.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from vsgym._checks import choice, finite_scalar
from vsgym.controllers import IBVS, InvariantFeatures
from vsgym.envs.servo_env import ServoEnv
from vsgym.envs.world import DISC_THICKNESS
from vsgym.geometry import invert, pose_error, transform_points

__all__ = ["ZoomControlEnv", "OBSERVATION_NAMES"]

OBSERVATION_NAMES: tuple[str, ...] = (
    "margin_left",
    "margin_right",
    "margin_top",
    "margin_bottom",
    "spread_u",
    "spread_v",
    "visible_fraction",
    "focal",
    "servo_error",
    "blob_diameter",
    "time",
    "last_zoom_rate",
)
"""The entries of the observation vector, in order (see ``ZoomControlEnv``)."""

# the unit of the precision term: 0.1 px at f = 1000 px
_PRECISION_UNIT = 1e-4


class ZoomControlEnv(ServoEnv):
    """The zoom of an eye-in-hand camera servoed by Malis' invariant controller.

    The arm carries a zooming pinhole camera (lens ``f_min`` to ``f_max`` px, the 8x
    range of the paper's 5.9-47.2 mm lens) that sees the malis7 target of seven small
    discs; features are colour blobs **detected** on the rendered image, so a small
    target gives imprecise centroids and a target that overflows the image loses points.

    **Positioning**: at every step the invariant controller (``vsgym.controllers``,
    ``InvariantFeatures`` with IBVS, gain ``gain``, the desired depths) computes the 6-DOF
    twist from the detected pixels with a *nominal* camera whose focal length is fixed
    (``nominal_focal``, times the episode's focal error): it never knows the true focal.
    While a point is lost the controller holds still, so zooming out can bring it back.

    **Action**: ``Box(-1, 1, (1,))``, the focal rate as a fraction of the lens' fastest
    (``max_zoom_rate`` px/s). NaN or infinite actions raise ``ValueError``.

    **Observation** (``Box``, 12 floats, ``OBSERVATION_NAMES``): what a zoom operator
    sees, no ground truth: the margins of the detected points to the left, right, top
    and bottom image borders (fractions of the image size), the spread of the points
    (extent over image size), the visible fraction of the points, the focal length
    (log scale, -1 at ``f_min``, 1 at ``f_max``), the servo error (log10 of the norm of
    the invariant error, / 3), the mean apparent disc diameter (log2(d / 8 px) / 3), the
    elapsed time (-1 at the start, 1 at the horizon) and the last zoom action.

    **Reward**, per step (each term in ``info["reward_terms"]``):
        - ``precision``: -0.01 x the mean detection error of the visible points in
          normalized image units (pixels / f, i.e. radians), per 1e-4 rad (0.1 px at
          f = 1000 px). It rewards zooming in: a centroid error of a fraction of a pixel
          is smaller, in the scene, at a long focal.
        - ``lost``: -0.1 x the fraction of points not detected.
        - ``time``: -0.01 while the camera is outside the success tolerance.
        - ``final``, at the horizon: the final positioning accuracy,
          -log10(max(translation error / ``success_translation``, rotation error /
          ``success_rotation``)) clipped to [-2, 2]; -2 if a point is lost then.
        - ``failure``: -10 when a joint reaches its limit (the episode ends).
        No term names a target size: the agent finds the trade-off itself.

    **Episode**: ``horizon`` steps of 1/30 s (truncated), from a start drawn as in
    ``ServoEnv`` (``difficulty``) such that every point is in view at the widest focal;
    the lens starts at ``initial_focal`` (default ``f_min``). **Success**: at the horizon,
    every point detected and the camera within ``success_translation`` m and
    ``success_rotation`` deg of the goal. The reference image is the exact projection
    of the target at the goal (taken once, carefully, not by the detector).

    Defaults: 320x240 image, f from 300 to 2400 px at up to 1500 px/s, discs of 3 mm
    radius 30 cm away at the goal (3 px at ``f_min``, 24 px at ``f_max``; the target
    overflows the image beyond about 1900 px), gain 2 /s, 200 steps (6.7 s), start
    difficulty 0.7 (3.5 cm translation std, up to 7 deg tilt and 21 deg roll), success
    within 2 mm and 0.5 deg.

    ``info`` adds to ``ServoEnv``'s: ``detection_error_px`` (mean over visible points),
    ``servo_error`` and ``twist``; ``detection`` holds the last detected pixels,
    visibility and blob sizes (what the heuristic zoom law reads).

    Args:
        image_size: (width, height) px.
        f_min, f_max: focal range of the lens, px.
        max_zoom_rate: fastest focal change, px/s.
        initial_focal: focal at the start of each episode (fixed-zoom baselines set it
            and never zoom).
        nominal_focal: the controller's focal (default sqrt(f_min f_max)).
        gain: lambda of the invariant controller, 1/s.
        horizon: steps per episode.
        disc_radius: radius of the target's discs, m.
        detection: "rendered" (colour blobs on the rendered image) or "fast" (the discs
            rasterized through the camera model, ``vsgym.envs.raster``: the same pixels
            without rendering, for training; evaluate on "rendered").
        difficulty, focal_error, depth_error, control, success_translation,
            success_rotation, render_mode: as for ``ServoEnv``.

    Version history: v0, first release.
    """

    def __init__(
        self,
        *,
        image_size: tuple[int, int] = (320, 240),
        f_min: float = 300.0,
        f_max: float = 2400.0,
        max_zoom_rate: float = 1500.0,
        initial_focal: float | None = None,
        nominal_focal: float | None = None,
        gain: float = 2.0,
        horizon: int = 200,
        disc_radius: float = 0.003,
        detection: str = "rendered",
        difficulty: float = 0.7,
        focal_error: float = 0.0,
        depth_error: float = 0.0,
        control: str = "kinematic",
        success_translation: float = 0.002,
        success_rotation: float = 0.5,
        render_mode: str | None = None,
    ) -> None:
        f_min = finite_scalar("f_min", f_min, positive=True)
        f_max = finite_scalar("f_max", f_max, positive=True)
        super().__init__(
            "pinhole",
            zoom=True,
            target="malis7",
            image_size=image_size,
            focal=f_min,
            lens=(f_min, f_max, finite_scalar("max_zoom_rate", max_zoom_rate, positive=True)),
            disc_radius=disc_radius,
            feature_source="detected",
            difficulty=difficulty,
            focal_error=focal_error,
            depth_error=depth_error,
            control=control,
            success_translation=success_translation,
            success_rotation=success_rotation,
            render_mode=render_mode,
        )
        self.detection_path = choice("detection", detection, ("rendered", "fast"))
        lens = self.camera0.zoom
        self.initial_focal = finite_scalar(
            "initial_focal", f_min if initial_focal is None else initial_focal, positive=True
        )
        if not lens.contains(self.initial_focal):
            raise ValueError(
                f"initial_focal must lie in the lens range [{f_min}, {f_max}], "
                f"got {self.initial_focal}"
            )
        self.nominal_focal = finite_scalar(
            "nominal_focal",
            math.sqrt(f_min * f_max) if nominal_focal is None else nominal_focal,
            positive=True,
        )
        self.gain = finite_scalar("gain", gain, positive=True)
        if not isinstance(horizon, int | np.integer) or horizon <= 0:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        self.horizon = int(horizon)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -10.0, 10.0, (len(OBSERVATION_NAMES),), dtype=np.float32
        )
        self.detection: dict[str, np.ndarray] = {}

    # --- measurements -----------------------------------------------------------------
    def _reference_image(self) -> np.ndarray:
        return self.camera.project(self._points_in_camera(self.T_wc_goal))[0]

    def _measure(self, T_wc):
        if self.detection_path == "fast":
            from vsgym.envs.raster import rasterize_discs

            self._last_image = None
            T_ct = invert(T_wc) @ self.T_wt
            n = T_ct[:3, 2]  # the discs face the target frame's -z; either sign will do
            # the visible face is half a disc thickness nearer the camera than the point
            centers = transform_points(T_ct, self.target.points) - 0.5 * DISC_THICKNESS * n
            det = rasterize_discs(self.camera, centers, n, self.disc_radius)
        else:
            from vsgym.envs.detect import detect_blobs

            self._last_image = self._render()
            det = detect_blobs(self._last_image, self._palette_uint8)
        self.detection = {"uv": det.uv, "visible": det.found, "pixels": det.pixels}
        return det.uv, det.found

    def _detection_error_px(self, uv: np.ndarray, visible: np.ndarray) -> float:
        if not visible.any():
            return float("nan")
        true_uv = self.camera.project(self._points_in_camera(self._T_wc))[0]
        return float(np.mean(np.linalg.norm(uv[visible] - true_uv[visible], axis=1)))

    def _servo(self, uv: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, float]:
        """The invariant controller's twist (6,) and error norm; zero while a point is lost."""
        if not visible.all():
            return np.zeros(6), float("nan")
        v, e = self._controller.twist(uv)
        if not np.all(np.isfinite(v)):
            return np.zeros(6), float("nan")
        return v, float(np.linalg.norm(e))

    def _observation(self, uv: np.ndarray, visible: np.ndarray):
        lens = self.camera.zoom
        size = np.array([self.camera.width, self.camera.height], dtype=float)
        obs = np.zeros(len(OBSERVATION_NAMES))
        if visible.any():
            lo, hi = uv[visible].min(axis=0) / size, uv[visible].max(axis=0) / size
            obs[0:4] = lo[0], 1 - hi[0], lo[1], 1 - hi[1]
            obs[4:6] = hi - lo
            d = 2 * np.sqrt(self.detection["pixels"][: self.n_points][visible] / np.pi)
            obs[9] = np.log2(np.mean(d) / 8.0) / 3
        obs[6] = visible.mean()
        obs[7] = 2 * math.log(self.camera.f / lens.f_min) / math.log(lens.f_max / lens.f_min) - 1
        err = self._servo_error
        obs[8] = np.log10(err) / 3 if np.isfinite(err) and err > 0 else 1.0
        obs[10] = 2 * self._steps / self.horizon - 1
        obs[11] = self._last_rate
        return np.clip(obs, -10, 10).astype(np.float32)

    # --- Gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Draw a start pose in view at the widest focal; set the lens to ``initial_focal``."""
        super(ServoEnv, self).reset(seed=seed)
        self._start_episode()  # checks the start view at camera0, the lens' widest
        self.camera = self.camera0.with_focal(self.initial_focal)
        m = self.nominal_model
        # the controller's camera: a fixed nominal focal (with this episode's error)
        nominal = m.camera.with_focal(self.nominal_focal * m.camera.f / self.camera0.f)
        self._controller = IBVS(
            InvariantFeatures(nominal), m.uv_star, m.depth_star, gain=self.gain, depth="desired"
        )
        self._last_rate = 0.0
        uv, visible = self._measure(self._T_wc)
        self._twist, self._servo_error = self._servo(uv, visible)
        errors = pose_error(self._T_wc, self.T_wc_goal)
        return self._observation(uv, visible), self._zoom_info(uv, visible, None, {}, errors)

    def step(self, action):
        """Apply the invariant controller's twist and the agent's zoom rate for one step."""
        rate = float(self._checked_action(action)[0])
        dt = self.robot.dt
        self.robot.apply_twist(np.clip(self._twist, -self.max_twist, self.max_twist), self._T_wc)
        self.camera = self.camera.zoomed(rate * self.camera.zoom.max_rate, dt)
        self._last_rate = rate
        self._steps += 1
        self._T_wc = self.robot.camera_pose()
        uv, visible = self._measure(self._T_wc)
        self._twist, self._servo_error = self._servo(uv, visible)

        t_err, r_err = pose_error(self._T_wc, self.T_wc_goal)
        within = t_err < self.success_translation and r_err < self.success_rotation
        at_horizon = self._steps >= self.horizon
        limit = self.robot.at_joint_limit()
        det_err = self._detection_error_px(uv, visible)
        precision = det_err / self.camera.f / _PRECISION_UNIT if visible.any() else 0.0
        terms = {
            "precision": -0.01 * precision,
            "lost": -0.1 * float(np.mean(~visible)),
            "time": 0.0 if within else -0.01,
            "final": 0.0,
            "failure": -10.0 if limit else 0.0,
        }
        if at_horizon:
            ratio = max(t_err / self.success_translation, r_err / self.success_rotation)
            terms["final"] = (
                float(np.clip(-np.log10(max(ratio, 1e-12)), -2, 2)) if visible.all() else -2.0
            )
        success = bool(at_horizon and visible.all() and within and not limit)
        reason = "success" if success else "joint_limit" if limit else None
        reward = float(sum(terms.values()))
        info = self._zoom_info(uv, visible, reason, terms, (t_err, r_err), det_err)
        return self._observation(uv, visible), reward, limit, at_horizon and not limit, info

    def _zoom_info(self, uv, visible, reason, terms, errors, det_err=None) -> dict:
        info = self._info(uv, visible, reason, terms, errors)
        if det_err is None:
            det_err = self._detection_error_px(uv, visible)
        info["detection_error_px"] = det_err
        info["servo_error"] = self._servo_error
        info["twist"] = self._twist.copy()
        return info
