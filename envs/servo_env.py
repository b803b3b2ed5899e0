"""The eye-in-hand visual-servoing environments (Gymnasium, PyBullet)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vsgym._checks import choice, finite_scalar
from vsgym._types import Pose
from vsgym.cameras import Camera, PinholeCamera, UnifiedCamera, ZoomLens
from vsgym.envs.robot import Robot
from vsgym.envs.world import World
from vsgym.geometry import invert, make_pose, pose_error, pose_from_rotvec, transform_points
from vsgym.targets import TARGET_NAMES, Target, get_target

__all__ = ["ServoEnv", "NominalModel"]

CameraKind = Literal["pinhole", "fisheye"]
FeatureSource = Literal["true", "detected"]
ObsMode = Literal["features", "image", "dict"]

# camera looking straight down, x_c = -y_w, y_c = -x_w, z_c = -z_w
_ERROR_NAMES = ("focal", "pp", "xi", "depth")

_LOOK_DOWN = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class NominalModel:
    """What an analytic controller may know in an episode: the (wrong) model and the goal.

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


class ServoEnv(gym.Env):
    """Eye-in-hand visual servoing with a 6-DOF arm (xArm6) carrying a camera.

    **Task**: bring the camera back to the goal pose, from which the reference image of
    the target was taken, using image features.

    **Action** (``Box(-1, 1, (6,))``, or 7 with zoom): the camera twist (v, omega) in the
    camera frame, scaled by ``max_speed`` (m/s) and ``max_rotation_speed`` (rad/s); with
    ``zoom``, a 7th entry is the focal rate as a fraction of the lens' largest rate. NaN
    or infinite actions raise ``ValueError``; finite ones are clipped to [-1, 1].

    **Observation** (``obs_mode``):
        - "features": ``Box`` of 5N + 1 floats: current pixels and reference pixels,
          each scaled to [-1, 1] over the image (u / W * 2 - 1, v / H * 2 - 1; 0 for a lost
          point), the visibility of each point (0 / 1), and the focal length scaled to
          [-1, 1] over the zoom range (0 without zoom).
        - "image": the camera image, ``Box(0, 255, (H, W, 3), uint8)``.
        - "dict": ``Dict(features=..., image=...)``.

    **Features** (``feature_source``): "true", the exact projection of the target points
    through the true camera (+ Gaussian ``pixel_noise``); "detected", colour-blob
    centroids on the rendered image.

    **Start**: the goal pose displaced by a random translation (normal, std 0.05 m x
    ``difficulty``) and rotation (tilt up to 10 deg x ``difficulty``, roll up to 30 deg x
    ``difficulty``), redrawn until every point is visible and the arm reaches it.
    Calibration errors (``focal_error``, ``pp_error``, ``xi_error``) and per-point depth
    errors (``depth_error``) are drawn uniformly in +-range each episode and define the
    nominal model (``nominal_model``) that analytic controllers must use; the true
    model renders.

    **Reward**: ``-feature_error - 0.01`` per step (feature error: mean distance between
    current and reference points in normalized image units, the size of the image), plus
    10 on success and -10 when a point is lost or a joint reaches its limit. Each term is
    in ``info["reward_terms"]``.

    **Episode end**: terminated on success (camera within ``success_translation`` m and
    ``success_rotation`` deg of the goal), on a lost point or at a joint limit; truncated
    by the time limit of the registered id. ``info`` holds ``pose_error_m``,
    ``rotation_error_deg``, ``feature_error``, ``visible_count``, ``lost_points`` and
    ``end_reason`` ("success", "lost_features", "joint_limit" or None).

    Args:
        camera: "pinhole" or "fisheye" (unified model).
        zoom: add the focal rate to the action (pinhole only).
        target: a name of ``vsgym.targets.TARGET_NAMES``.
        target_scale: scale of the papers' point sets (they are 1 m away at the goal).
        image_size: (width, height) in pixels.
        focal: true focal length, px (default: the width for a pinhole, 500 px on
            640x480 for the fisheye).
        xi: unified-model parameter of the fisheye.
        feature_source: "true" or "detected".
        obs_mode: "features", "image" or "dict".
        difficulty: scale of the random start displacement.
        pixel_noise: std of the noise on true features, px.
        focal_error, pp_error, xi_error, depth_error: half-ranges of the per-episode
            calibration errors (relative, px, absolute, relative).
        control: "velocity" (motors + physics) or "kinematic".
        max_speed, max_rotation_speed: twist of a unit action.
        success_translation, success_rotation: success tolerances (m, deg).
        lens: (f_min, f_max, max_rate) of the zoom lens, px and px/s (default
            (0.5 f, 4 f, 2 f)); ``focal`` is the focal at the start of an episode.
        disc_radius: radius of the target's discs, m (default 25 mm, 6 mm for malis7,
            times ``target_scale`` / 0.3).
        render_mode: None, "rgb_array" (the camera image) or "human" (PyBullet GUI).

    Version history: v0, first release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(
        self,
        camera: CameraKind = "pinhole",
        *,
        zoom: bool = False,
        target: str = "square",
        target_scale: float = 0.3,
        image_size: tuple[int, int] | None = None,
        focal: float | None = None,
        xi: float = 1.71,
        feature_source: FeatureSource = "true",
        obs_mode: ObsMode = "features",
        difficulty: float = 1.0,
        pixel_noise: float = 0.0,
        focal_error: float = 0.0,
        pp_error: float = 0.0,
        xi_error: float = 0.0,
        depth_error: float = 0.0,
        control: Literal["velocity", "kinematic"] = "velocity",
        max_speed: float = 0.1,
        max_rotation_speed: float = 0.5,
        success_translation: float = 0.002,
        success_rotation: float = 0.5,
        lens: tuple[float, float, float] | None = None,
        disc_radius: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        choice("camera", camera, ("pinhole", "fisheye"))
        choice("target", target, TARGET_NAMES)
        self.feature_source = choice("feature_source", feature_source, ("true", "detected"))
        self.obs_mode = choice("obs_mode", obs_mode, ("features", "image", "dict"))
        if render_mode is not None:
            choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        if zoom and camera != "pinhole":
            raise ValueError("zoom is available for the pinhole camera only")
        if lens is not None and not zoom:
            raise ValueError(f"lens={lens} needs zoom=True")
        self.render_mode = render_mode
        self.difficulty = finite_scalar("difficulty", difficulty, nonneg=True)
        self.pixel_noise = finite_scalar("pixel_noise", pixel_noise, nonneg=True)
        self.errors = {
            "focal": finite_scalar("focal_error", focal_error, nonneg=True),
            "pp": finite_scalar("pp_error", pp_error, nonneg=True),
            "xi": finite_scalar("xi_error", xi_error, nonneg=True),
            "depth": finite_scalar("depth_error", depth_error, nonneg=True),
        }
        if self.errors["focal"] >= 1 or self.errors["depth"] >= 1:
            raise ValueError("focal_error and depth_error must be < 1 (relative errors)")
        self.success_translation = finite_scalar(
            "success_translation", success_translation, positive=True
        )
        self.success_rotation = np.deg2rad(
            finite_scalar("success_rotation", success_rotation, positive=True)
        )
        self.max_twist = np.array(
            [finite_scalar("max_speed", max_speed, positive=True)] * 3
            + [finite_scalar("max_rotation_speed", max_rotation_speed, positive=True)] * 3
        )

        # true camera
        if camera == "pinhole":
            w, h = image_size or (128, 128)
            f = focal or float(w)
            zoom_lens = None
            if zoom:
                f_min, f_max, rate = lens or (0.5 * f, 4.0 * f, 2.0 * f)
                zoom_lens = ZoomLens(f_min, f_max, max_rate=rate)
                if not zoom_lens.contains(f):
                    raise ValueError(f"focal {f} is outside the lens range [{f_min}, {f_max}]")
            self.camera0: Camera = PinholeCamera(f, w / 2, h / 2, w, h, zoom=zoom_lens)
        else:
            w, h = image_size or (640, 480)
            self.camera0 = UnifiedCamera(focal or 500.0, w / 2, h / 2, w, h, xi)
        self.camera = self.camera0
        self.zoom = zoom

        # the scaled target and the goal
        base = get_target(target)
        s = finite_scalar("target_scale", target_scale, positive=True)
        desired = base.desired_pose.copy()
        desired[:3, 3] *= s
        self.target = Target(base.name, base.points * s, desired, base.source)
        self.T_wc_goal = make_pose(_LOOK_DOWN, [0.40, 0.0, 0.50])
        self.T_wt = self.T_wc_goal @ invert(self.target.desired_pose)
        self.disc_radius = (
            finite_scalar("disc_radius", disc_radius, positive=True)
            if disc_radius is not None
            else (0.025 if target != "malis7" else 0.006) * s / 0.3
        )

        self.world = World(gui=render_mode == "human")
        self.robot = Robot(self.world, control=control)
        self.world.set_target(
            self.target, self.T_wt, disc_radius=self.disc_radius, board=self.target.coplanar
        )
        self.q_goal, err = self.robot.inverse_kinematics(self.T_wc_goal)
        if err > 1e-5:
            raise RuntimeError(f"the goal pose is out of the arm's reach (IK residual {err:.2e})")
        self._renderer = None
        self._uv_goal: np.ndarray | None = None
        self._T_wc = self.T_wc_goal

        n = self.target.n_points
        self.n_points = n
        act_dim = 7 if zoom else 6
        self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), dtype=np.float32)
        feat_space = spaces.Box(-10.0, 10.0, (5 * n + 1,), dtype=np.float32)
        img_space = spaces.Box(0, 255, (h, w, 3), dtype=np.uint8)
        self.observation_space = {
            "features": feat_space,
            "image": img_space,
            "dict": spaces.Dict({"features": feat_space, "image": img_space}),
        }[obs_mode]
        self.nominal_model: NominalModel | None = None
        self._uv_star = np.zeros((n, 2))
        self._last_image: np.ndarray | None = None

    # --- helpers ----------------------------------------------------------------------
    def _points_in_camera(self, T_wc: Pose) -> np.ndarray:
        return transform_points(invert(T_wc) @ self.T_wt, self.target.points)

    def _render(self) -> np.ndarray:
        from vsgym.envs.render import FisheyeRenderer, PinholeRenderer

        fisheye = isinstance(self.camera0, UnifiedCamera)
        if self._renderer is None:
            # the eye-in-hand camera leaves the arm out: TinyRenderer has no culling and
            # would pay for its meshes even out of view
            cid, hide = self.world.client_id, (self.robot.body,)
            self._renderer = (
                FisheyeRenderer(cid, self.camera0, hide=hide)
                if fisheye
                else PinholeRenderer(cid, hide=hide)
            )
        if fisheye:
            return self._renderer.render(self._T_wc).rgb
        return self._renderer.render(self.camera, self._T_wc).rgb

    def _measure(self, T_wc: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Current pixels (N, 2) and visibility (N,) of the target points seen from T_wc."""
        self._last_image = None
        if self.feature_source == "detected" or self.obs_mode != "features":
            self._last_image = self._render()
        if self.feature_source == "detected":
            from vsgym.envs.detect import detect_blobs

            det = detect_blobs(self._last_image, self._palette_uint8)
            return det.uv, det.found
        uv, valid = self.camera.project(self._points_in_camera(T_wc))
        visible = valid & self.camera.in_image(uv)
        if self.pixel_noise > 0:
            uv = uv + self.np_random.normal(0.0, self.pixel_noise, uv.shape)
        return uv, visible

    @property
    def _palette_uint8(self) -> np.ndarray:
        from vsgym.envs.detect import PALETTE

        return PALETTE[: self.n_points]

    def _scaled(self, uv: np.ndarray, visible: np.ndarray) -> np.ndarray:
        size = np.array([self.camera.width, self.camera.height], dtype=float)
        with np.errstate(invalid="ignore"):
            out = np.where(visible[:, None], uv / size * 2 - 1, 0.0)
        return np.clip(out, -10, 10)

    def _observation(self, uv: np.ndarray, visible: np.ndarray):
        focal = 0.0
        if self.zoom:
            lens = self.camera.zoom
            focal = (self.camera.f - lens.f_min) / (lens.f_max - lens.f_min) * 2 - 1
        feats = np.concatenate(
            [
                self._scaled(uv, visible).ravel(),
                self._star_scaled,
                visible.astype(float),
                [focal],
            ]
        ).astype(np.float32)
        if self.obs_mode == "features":
            return feats
        if self.obs_mode == "image":
            return self._last_image
        return {"features": feats, "image": self._last_image}

    def _fixed_errors(self, errors: Any) -> dict[str, Any]:
        """Check ``options["errors"]``: signed errors that replace this episode's draws."""
        if not isinstance(errors, dict):
            raise TypeError(f"options['errors'] must be a dict, got {type(errors).__name__}")
        out: dict[str, Any] = {}
        for name, value in errors.items():
            choice("error name", name, _ERROR_NAMES)
            if name == "depth":
                d = np.broadcast_to(np.asarray(value, dtype=float), (self.n_points,)).copy()
                if not np.all(np.isfinite(d)) or np.any(d <= -1):
                    raise ValueError(f"depth errors must be finite and > -1, got {value}")
                out[name] = d
            else:
                out[name] = finite_scalar(f"{name} error", value)
        if out.get("focal", 0.0) <= -1:
            raise ValueError(f"the focal error must be > -1, got {out['focal']}")
        if "xi" in out and not isinstance(self.camera0, UnifiedCamera):
            raise ValueError("an xi error needs the fisheye camera")
        return out

    def _nominal(self, fixed: dict[str, Any] | None = None) -> NominalModel:
        rng, e = self.np_random, self.errors
        fixed = fixed or {}

        def draw(name: str, size=None):
            # drawn even when fixed, in the order of the random case, so that fixed
            # errors leave the start pose of a seed unchanged
            value = rng.uniform(-e[name], e[name], size)
            return fixed.get(name, value)

        cam = self.camera0
        changes: dict[str, Any] = {
            "f": cam.f * (1 + draw("focal")),
            "u0": cam.u0 + draw("pp"),
            "v0": cam.v0 + draw("pp"),
            "zoom": None,
        }
        if isinstance(cam, UnifiedCamera):
            changes["xi"] = max(0.0, cam.xi + draw("xi"))
        model = dataclasses.replace(cam, **changes)
        X_star = transform_points(invert(self.target.desired_pose), self.target.points)
        depth = model.depth(X_star) * (1 + draw("depth", self.n_points))
        return NominalModel(
            model,
            self.target,
            self._uv_star.copy(),
            depth,
            self.max_twist,
            cam.zoom,
            self.robot.dt,
            cam.f,
        )

    def _reference_image(self) -> np.ndarray:
        """Pixels of the target at the goal, measured as the episode's features will be.

        With detected features the reference comes from the same detector on the image
        rendered at the goal, so that its small biases cancel at the goal.
        """
        if self.feature_source == "true":
            return self.camera.project(self._points_in_camera(self.T_wc_goal))[0]
        from vsgym.envs.detect import detect_blobs

        self._T_wc = self.T_wc_goal
        det = detect_blobs(self._render(), self._palette_uint8)
        if not det.found.all():
            raise RuntimeError(f"points {np.flatnonzero(~det.found)} not detected at the goal")
        return det.uv

    # --- Gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode from a random displacement of the goal pose.

        Args:
            seed: the episode's seed.
            options: optional ``{"errors": {...}}``: signed calibration and depth errors
                for this episode instead of the random draws, with the names and
                conventions of the constructor's ranges: ``focal`` (f_hat = f (1 + e)),
                ``pp`` (px, u0 and v0 shifted by e), ``xi`` (xi_hat = xi + e, fisheye)
                and ``depth``, a scalar or (N,) per-point relative errors (Z_hat_i =
                Z_i (1 + e_i)). Errors not named are drawn as usual; the start pose of a
                seed does not depend on them.
        """
        fixed = None
        if options is not None and "errors" in options:
            fixed = self._fixed_errors(options["errors"])
        super().reset(seed=seed)
        self._start_episode(fixed)
        uv, visible = self._measure(self._T_wc)
        errors = pose_error(self._T_wc, self.T_wc_goal)
        return self._observation(uv, visible), self._info(uv, visible, None, {}, errors)

    def _start_episode(self, fixed: dict | None = None) -> None:
        """Draw the episode's nominal model (``fixed`` errors) and start pose; move there."""
        self.camera = self.camera0
        self.robot.reset_joints(self.q_goal)
        if self._uv_goal is None:
            self._uv_goal = self._reference_image()
        self._uv_star = self._uv_goal
        self._star_scaled = self._scaled(self._uv_star, np.ones(self.n_points, bool)).ravel()
        self.nominal_model = self._nominal(fixed)
        rng, d = self.np_random, self.difficulty
        for _ in range(200):
            rv = rng.uniform(-1, 1, 3) * np.deg2rad([10.0, 10.0, 30.0]) * d
            T = self.T_wc_goal @ pose_from_rotvec(rv, rng.normal(0.0, 0.05 * d, 3))
            if not self.camera.visible(self._points_in_camera(T)).all():
                continue
            q, err = self.robot.inverse_kinematics(T, self.q_goal)
            if err < 1e-5:
                break
        else:
            raise RuntimeError("no reachable start pose with the target in view in 200 draws")
        self.robot.reset_joints(q)
        self._T_wc = self.robot.camera_pose()
        self._steps = 0

    def step(self, action):
        """Apply a scaled camera twist (and zoom rate) for one control period."""
        a = self._checked_action(action)
        self.robot.apply_twist(a[:6] * self.max_twist, self._T_wc)
        if self.zoom:
            lens = self.camera.zoom
            self.camera = self.camera.zoomed(a[6] * lens.max_rate, self.robot.dt)
        self._steps += 1
        self._T_wc = self.robot.camera_pose()
        uv, visible = self._measure(self._T_wc)
        t_err, r_err = pose_error(self._T_wc, self.T_wc_goal)
        success = bool(t_err < self.success_translation and r_err < self.success_rotation)
        lost = not visible.all()
        limit = self.robot.at_joint_limit()
        reason = (
            "success" if success else "lost_features" if lost else "joint_limit" if limit else None
        )
        feat_err = self._feature_error(uv, visible)
        terms = {
            "feature_error": -feat_err,
            "time": -0.01,
            "success": 10.0 if success else 0.0,
            "failure": -10.0 if reason in ("lost_features", "joint_limit") else 0.0,
        }
        reward = float(sum(terms.values()))
        obs = self._observation(uv, visible)
        info = self._info(uv, visible, reason, terms, (t_err, r_err), -terms["feature_error"])
        return obs, reward, reason is not None, False, info

    def _checked_action(self, action) -> np.ndarray:
        """The action as floats clipped to [-1, 1]; a wrong shape or NaN raise ValueError."""
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or infinite values: {a}")
        return np.clip(a, -1.0, 1.0)

    def _feature_error(self, uv: np.ndarray, visible: np.ndarray) -> float:
        if not visible.any():
            return 2.0
        size = np.array([self.camera.width, self.camera.height], dtype=float)
        d = np.linalg.norm((uv[visible] - self._uv_star[visible]) / size, axis=-1)
        return float(np.mean(d))

    def _info(self, uv, visible, reason, terms, errors, feature_error=None) -> dict:
        t_err, r_err = errors
        if feature_error is None:
            feature_error = self._feature_error(uv, visible)
        return {
            "pose_error_m": float(t_err),
            "rotation_error_deg": float(np.rad2deg(r_err)),
            "feature_error": feature_error,
            "visible_count": int(visible.sum()),
            "lost_points": [int(i) for i in np.flatnonzero(~visible)],
            "end_reason": reason,
            "is_success": reason == "success",
            "reward_terms": terms,
            "uv": uv,
            "focal": float(self.camera.f),
        }

    def render(self):
        """The camera image (``rgb_array``); the GUI draws itself in ``human`` mode."""
        if self.render_mode == "rgb_array":
            return self._last_image if self._last_image is not None else self._render()
        return None

    def close(self) -> None:
        """Release the PyBullet client; safe to call twice."""
        self.world.close()
