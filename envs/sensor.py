"""The eye-in-hand camera sensor: a configuration dataclass and ``measure(T_wc)``.

``SensorConfig`` says what the camera is (model, image size, intrinsics, zoom lens, mount
on the arm's last link), how its features are obtained (``features``: "true", the exact
projection of the target points; "detected", colour-blob centroids on the rendered image;
"raster", the discs rasterized through the camera model, the same pixels as "detected"
without rendering) and its exposure. ``EyeInHandCamera`` turns a camera pose into a
``Measurement`` (pixels, visibility, image) of the target that its ``World`` holds.

**Motion blur** (``exposure`` T > 0 s): ``open_shutter(T_wc, dt)`` marks the start of a
control period (camera pose, focal, target pose); the next ``measure`` integrates the
image over the period's last T seconds: K sub-frames evenly spaced from the start to the
end of the exposure, the camera and target poses interpolated between the period's start
and end (translation linear, rotation ``scipy`` Slerp), the focal linear (a zoom rate is
constant over a step), and the K images averaged with equal weights. K is one more than
the largest image motion of a target point over the exposure in pixels (``SUBFRAME_PX``),
so that sub-frames are at most a pixel apart and a disc moving v px leaves a streak of
v px, capped at ``max_subframes`` (16: beyond 15 px of motion the sub-frames are further
apart); no motion, one sub-frame. The rendered path averages K rendered images; the raster path
averages K rasterized ones (``vsgym.envs.raster.blurred_raster_image``); both then detect
the colour blobs as usual, so a smeared disc gives a shifted, stretched or lost blob.
Exact ("true") features are not blurred. A measurement without an open shutter (the
start of an episode, a reference image) is a still image at its pose.

Conventions: camera frame x right, y down, z forward; ``T_wc`` maps camera-frame
coordinates into the world frame; pixels (u, v) with the pixel-centre convention of
``vsgym.envs.render``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from vsgym._checks import choice, finite_scalar, float_array, positive_int
from vsgym._types import Pose
from vsgym.cameras import Camera, PinholeCamera, UnifiedCamera, ZoomLens
from vsgym.envs.robot import DEFAULT_HAND_EYE
from vsgym.envs.world import DISC_THICKNESS, World
from vsgym.geometry import invert, transform_points

__all__ = ["SensorConfig", "Measurement", "EyeInHandCamera", "CAMERA_MODELS", "FEATURE_SOURCES"]

CameraModel = Literal["pinhole", "fisheye"]
FeatureSource = Literal["true", "detected", "raster"]
CAMERA_MODELS: tuple[str, ...] = ("pinhole", "fisheye")
"""Camera models of the sensor: ``PinholeCamera`` and the unified ``UnifiedCamera``."""
FEATURE_SOURCES: tuple[str, ...] = ("true", "detected", "raster")
"""Where the features come from (see the module docstring)."""
SUBFRAME_PX = 1.0
"""Largest image motion (px) between sub-frames: K = ceil(motion / SUBFRAME_PX) + 1."""


@dataclass(frozen=True)
class SensorConfig:
    """What the eye-in-hand camera is and how it measures.

    Attributes:
        model: "pinhole" or "fisheye" (unified model).
        image_size: (width, height) px (default 128x128 pinhole, 640x480 fisheye).
        focal: focal length at the start of an episode, px (default: the width for a
            pinhole, 500 px for the fisheye).
        xi: unified-model parameter of the fisheye.
        zoom: a zoom lens (pinhole only).
        lens: (f_min, f_max, max_rate) of the zoom lens, px and px/s (default
            (0.5 f, 4 f, 2 f)).
        features: "true", "detected" or "raster".
        pixel_noise: std of Gaussian noise added to the features, px (every source).
        exposure: exposure time, s (0: an instantaneous image; > 0: motion blur over
            the last ``exposure`` s of each control period, at most one period).
        max_subframes: most sub-frames of a blurred image (the cap on K).
        initial_focal: focal to which the lens is set once the start pose is drawn
            (None: ``focal``); start poses are checked at ``focal``.
        mount: (4, 4) pose of the camera in the arm's last link (T_link_cam).

    Raises:
        ValueError: a value out of its domain (the message names it).
    """

    model: CameraModel = "pinhole"
    image_size: tuple[int, int] | None = None
    focal: float | None = None
    xi: float = 1.71
    zoom: bool = False
    lens: tuple[float, float, float] | None = None
    features: FeatureSource = "true"
    pixel_noise: float = 0.0
    exposure: float = 0.0
    initial_focal: float | None = None
    max_subframes: int = 16
    mount: Pose = field(default_factory=lambda: DEFAULT_HAND_EYE.copy(), compare=False)

    def __post_init__(self) -> None:
        choice("camera", self.model, CAMERA_MODELS)
        choice("feature_source", self.features, FEATURE_SOURCES)
        if self.zoom and self.model != "pinhole":
            raise ValueError("zoom is available for the pinhole camera only")
        if self.lens is not None and not self.zoom:
            raise ValueError(f"lens={self.lens} needs zoom=True")
        if self.initial_focal is not None and not self.zoom:
            raise ValueError(f"initial_focal={self.initial_focal} needs zoom=True")
        finite_scalar("pixel_noise", self.pixel_noise, nonneg=True)
        finite_scalar("exposure", self.exposure, nonneg=True)
        positive_int("max_subframes", self.max_subframes)
        float_array("mount", self.mount, (4, 4))
        if self.focal is not None:
            finite_scalar("focal", self.focal, positive=True)

    def camera(self) -> Camera:
        """The true camera at the start of an episode (its ``zoom`` holds the lens).

        Raises:
            ValueError: ``focal`` outside the lens range.
        """
        if self.model == "pinhole":
            w, h = self.image_size or (128, 128)
            f = self.focal or float(w)
            lens = None
            if self.zoom:
                f_min, f_max, rate = self.lens or (0.5 * f, 4.0 * f, 2.0 * f)
                lens = ZoomLens(f_min, f_max, max_rate=rate)
                if not lens.contains(f):
                    raise ValueError(f"focal {f} is outside the lens range [{f_min}, {f_max}]")
                if self.initial_focal is not None and not lens.contains(self.initial_focal):
                    raise ValueError(
                        f"initial_focal must lie in the lens range [{f_min}, {f_max}], "
                        f"got {self.initial_focal}"
                    )
            return PinholeCamera(f, w / 2, h / 2, w, h, zoom=lens)
        w, h = self.image_size or (640, 480)
        return UnifiedCamera(self.focal or 500.0, w / 2, h / 2, w, h, self.xi)


@dataclass
class Measurement:
    """What the sensor gives at one camera pose.

    Attributes:
        uv: (N, 2) pixels of the target points (NaN or meaningless where not visible).
        visible: (N,) bool, whether each point was measured.
        image: the rendered RGB image (H, W, 3) uint8, or None where none was rendered.
        pixels: (N,) blob areas in pixels (detected and raster features), else None.
    """

    uv: np.ndarray
    visible: np.ndarray
    image: np.ndarray | None = None
    pixels: np.ndarray | None = None


class EyeInHandCamera:
    """The camera on the arm: renders, detects and projects the target of a ``World``.

    Args:
        config: the sensor configuration.
        world: the world whose target (``world.target``, ``world.target_pose``) it sees.
        hide: bodies left out of the rendered images (the arm that carries it).
    """

    def __init__(self, config: SensorConfig, world: World, *, hide: tuple[int, ...] = ()) -> None:
        self.config = config
        self.world = world
        self.camera0: Camera = config.camera()
        self.camera: Camera = self.camera0
        self._hide = hide
        self._renderer = None
        self._shutter: tuple[Pose, Camera, Pose, float] | None = None

    @property
    def n_points(self) -> int:
        """Number of target points."""
        return self.world.target.n_points

    @property
    def palette(self) -> np.ndarray:
        """The colours of the target's discs (``vsgym.envs.detect.PALETTE``)."""
        from vsgym.envs.detect import PALETTE

        return PALETTE[: self.n_points]

    # --- the lens ------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start camera (``camera0``), no exposure under way."""
        self.camera = self.camera0
        self._shutter = None

    def open_shutter(self, T_wc: Pose, dt: float) -> None:
        """Start a control period of ``dt`` s at camera pose ``T_wc`` (world frame).

        Records the camera pose, the lens and the target pose now, from which the next
        ``measure`` interpolates its exposure (the period's last ``exposure`` s). Does
        nothing without motion blur (``exposure`` 0).

        Raises:
            ValueError: an exposure longer than the period.
        """
        exposure = self.config.exposure
        if exposure == 0:
            return
        if exposure > dt:
            raise ValueError(
                f"exposure={exposure} s is longer than the control period dt={dt} s: an "
                "image integrates at most one period"
            )
        T = np.array(T_wc, dtype=float)
        self._shutter = (T, self.camera, self.world.target_pose, exposure / dt)

    def start(self) -> None:
        """Set the lens to the configuration's ``initial_focal``, if it has one."""
        if self.config.initial_focal is not None:
            self.camera = self.camera0.with_focal(self.config.initial_focal)

    def zoom(self, rate: float, dt: float) -> None:
        """Change the focal at ``rate`` px/s for ``dt`` s (clipped by the lens)."""
        self.camera = self.camera.zoomed(rate, dt)

    # --- measurements --------------------------------------------------------------------
    def points_in_world(self) -> np.ndarray:
        """(N, 3) target points in the world frame, where the target is now."""
        return transform_points(self.world.target_pose, self.world.target.points)

    def points_in_camera(self, T_wc: Pose) -> np.ndarray:
        """(N, 3) target points in the frame of a camera at ``T_wc``."""
        return transform_points(invert(T_wc) @ self.world.target_pose, self.world.target.points)

    def project(self, T_wc: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Exact pixels (N, 2) through the current camera, and visibility (N,)."""
        return self.camera._project_visible(self.points_in_camera(T_wc))  # a float array

    def render(self, T_wc: Pose, camera: Camera | None = None) -> np.ndarray:
        """The RGB image (H, W, 3) uint8 at ``T_wc`` of ``camera`` (default the current)."""
        from vsgym.envs.render import renderer_for

        if self._renderer is None:
            # the eye-in-hand camera leaves the arm out: TinyRenderer has no culling and
            # would pay for its meshes even out of view
            self._renderer = renderer_for(self.world.client_id, self.camera0, hide=self._hide)
        self.world.sync_target()
        return self._renderer.render(T_wc, camera=camera or self.camera).rgb

    def measure(
        self,
        T_wc: Pose,
        rng: np.random.Generator | None = None,
        *,
        image: bool = False,
        noise: bool = True,
    ) -> Measurement:
        """The features of the target seen from ``T_wc``.

        Args:
            T_wc: camera pose in the world frame.
            rng: the generator of the pixel noise (needed when ``pixel_noise`` > 0).
            image: render the image even when the features do not need it.
            noise: add the configuration's pixel noise (False: e.g. a reference image).

        Raises:
            ValueError: pixel noise without a generator.
        """
        cfg = self.config
        shutter, self._shutter = self._shutter, None  # an exposure makes one image
        if cfg.exposure > 0:
            frames = self._subframes(T_wc, shutter)
            img = self._render_frames(frames) if cfg.features == "detected" or image else None
            det = None
            if cfg.features == "raster":
                det = self._raster_frames(frames)
            elif cfg.features == "detected":
                det = self._detect(T_wc, img)
        else:
            img = self.render(T_wc) if cfg.features == "detected" or image else None
            det = None if cfg.features == "true" else self._detect(T_wc, img)
        pixels = None
        if det is None:
            uv, visible = self.project(T_wc)
        else:
            uv, visible, pixels = det.uv, det.found, det.pixels
        if noise and cfg.pixel_noise > 0:
            if rng is None:
                raise ValueError("pixel_noise > 0 needs a generator (rng)")
            uv = uv + rng.normal(0.0, cfg.pixel_noise, uv.shape)
        return Measurement(uv, visible, img, pixels)

    def _disc_faces(self, T_wc: Pose, T_wt: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N, 3) of the discs' visible faces and their normal, camera frame."""
        T_ct = invert(T_wc) @ T_wt
        n = T_ct[:3, 2]  # the discs face the target frame's -z; either sign will do
        # the visible face is half a disc thickness nearer the camera than the point
        return transform_points(T_ct, self.world.target.points) - 0.5 * DISC_THICKNESS * n, n

    def _detect(self, T_wc: Pose, img: np.ndarray | None):
        if self.config.features == "raster":
            from vsgym.envs.raster import rasterize_discs

            centers, n = self._disc_faces(T_wc, self.world.target_pose)
            return rasterize_discs(self.camera, centers, n, self.world.disc_radius)
        from vsgym.envs.detect import detect_blobs

        return detect_blobs(img, self.palette)

    # --- motion blur -------------------------------------------------------------------
    def _subframes(self, T_wc: Pose, shutter) -> list[tuple[Pose, Camera, Pose]]:
        """(T_wc, camera, T_wt) of each sub-frame of the exposure that ends now."""
        end = (np.asarray(T_wc, dtype=float), self.camera, self.world.target_pose)
        if shutter is None:  # no period under way: a still image
            return [end]
        T0, camera0, T_wt0, fraction = shutter
        s0 = 1.0 - fraction  # the exposure covers [s0, 1] of the period
        path = _Path(T0, end[0], camera0, self.camera, T_wt0, end[2])
        a, b = path.at(np.array([s0, 1.0]))
        motion = self._image_motion(a, b)
        if motion == 0:  # nothing moved in the image: the still image at the end
            return [end]
        k = min(math.ceil(motion / SUBFRAME_PX) + 1, self.config.max_subframes)
        return path.at(np.linspace(s0, 1.0, k))

    def _image_motion(self, a, b) -> float:
        """Largest image motion (px) of a target point between two sub-frames (0 if none)."""
        uv = []
        for T_wc, camera, T_wt in (a, b):
            X = transform_points(invert(T_wc) @ T_wt, self.world.target.points)
            uv.append(camera.project(X))
        ok = uv[0][1] & uv[1][1]
        if not ok.any():
            return 0.0
        return float(np.max(np.linalg.norm(uv[1][0][ok] - uv[0][0][ok], axis=1)))

    def _render_frames(self, frames) -> np.ndarray:
        """The mean of the sub-frames' rendered images (a moving target is moved back)."""
        world, T_wt = self.world, self.world.target_pose
        total = None
        for T_wc, camera, T_wt_k in frames:
            if T_wt_k is not T_wt:
                world.move_target(T_wt_k)
            img = self.render(T_wc, camera=camera)
            total = img.astype(np.float64) if total is None else total + img
        if world.target_pose is not T_wt:
            world.move_target(T_wt)
        return np.rint(total / len(frames)).astype(np.uint8)

    def raster_image(self, T_wc: Pose) -> np.ndarray:
        """The fast path's image (H, W, 3) uint8 at ``T_wc``: the discs on white.

        Blurred over the exposure under way (``open_shutter``, without consuming it), a
        still image without one; the colour detector of "raster" features reads it (for
        figures and tests: the detection draws only the box that the discs cover).
        """
        from vsgym.envs.raster import BACKGROUND, blurred_raster_image

        frames = self._subframes(T_wc, self._shutter if self.config.exposure > 0 else None)
        faces = [self._disc_faces(T, W) for T, _, W in frames]
        crop, (r0, c0) = blurred_raster_image(
            [camera for _, camera, _ in frames],
            [c for c, _ in faces],
            [n for _, n in faces],
            self.world.disc_radius,
            self.palette,
        )
        img = np.empty((self.camera.height, self.camera.width, 3), np.uint8)
        img[:] = BACKGROUND.astype(np.uint8)
        img[r0 : r0 + crop.shape[0], c0 : c0 + crop.shape[1]] = crop
        return img

    def _raster_frames(self, frames):
        """Blob detection on the mean of the sub-frames' rasterized images."""
        from vsgym.envs.raster import detect_blurred_discs

        faces = [self._disc_faces(T_wc, T_wt) for T_wc, _, T_wt in frames]
        return detect_blurred_discs(
            [camera for _, camera, _ in frames],
            [c for c, _ in faces],
            [n for _, n in faces],
            self.world.disc_radius,
            self.palette,
        )


class _Path:
    """Camera pose, lens and target pose over a control period, at fractions s in [0, 1].

    Poses: translation linear, rotation by Slerp (a constant twist over a short step);
    the focal linear (a constant zoom rate). An end that does not change is returned as
    is, so that a static target or a fixed lens is never copied.
    """

    def __init__(self, T0: Pose, T1: Pose, camera0: Camera, camera1: Camera, W0: Pose, W1: Pose):
        self.camera0, self.camera1 = camera0, camera1
        self.T = (T0, T1, _slerp(T0, T1))
        self.W = (W0, W1, None if W0 is W1 or np.array_equal(W0, W1) else _slerp(W0, W1))

    def at(self, s: np.ndarray) -> list[tuple[Pose, Camera, Pose]]:
        poses = _interpolate(*self.T, s)
        W0, W1, slerp = self.W
        targets = [W1] * len(s) if slerp is None else _interpolate(W0, W1, slerp, s)
        f0, f1 = self.camera0.f, self.camera1.f
        cams = [
            self.camera1 if f0 == f1 else self.camera1.with_focal(f0 + si * (f1 - f0)) for si in s
        ]
        return list(zip(poses, cams, targets, strict=True))


def _slerp(T0: Pose, T1: Pose) -> Slerp:
    return Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))


def _interpolate(T0: Pose, T1: Pose, slerp: Slerp, s: np.ndarray) -> list[Pose]:
    out = np.tile(np.eye(4), (len(s), 1, 1))
    out[:, :3, :3] = slerp(s).as_matrix()
    out[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    return list(out)
