"""The eye-in-hand camera sensor: a configuration dataclass and ``measure(T_wc)``.

``SensorConfig`` says what the camera is (model, image size, intrinsics, zoom lens, mount
on the arm's last link), how its features are obtained (``features``: "true", the exact
projection of the target points; "detected", colour-blob centroids on the rendered image;
"raster", the discs rasterized through the camera model, the same pixels as "detected"
without rendering) and its exposure. ``EyeInHandCamera`` turns a camera pose into a
``Measurement`` (pixels, visibility, image) of the target that its ``World`` holds.

Conventions: camera frame x right, y down, z forward; ``T_wc`` maps camera-frame
coordinates into the world frame; pixels (u, v) with the pixel-centre convention of
``vsgym.envs.render``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vsgym._checks import choice, finite_scalar, float_array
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
        exposure: exposure time, s; only 0 (an instantaneous image) is implemented.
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
        if finite_scalar("exposure", self.exposure, nonneg=True) > 0:
            raise ValueError(
                f"exposure={self.exposure}: only exposure=0 (no motion blur) is implemented"
            )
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
        """Back to the start camera (``camera0``)."""
        self.camera = self.camera0

    def start(self) -> None:
        """Set the lens to the configuration's ``initial_focal``, if it has one."""
        if self.config.initial_focal is not None:
            self.camera = self.camera0.with_focal(self.config.initial_focal)

    def zoom(self, rate: float, dt: float) -> None:
        """Change the focal at ``rate`` px/s for ``dt`` s (clipped by the lens)."""
        self.camera = self.camera.zoomed(rate, dt)

    # --- measurements --------------------------------------------------------------------
    def points_in_camera(self, T_wc: Pose) -> np.ndarray:
        """(N, 3) target points in the frame of a camera at ``T_wc``."""
        return transform_points(invert(T_wc) @ self.world.target_pose, self.world.target.points)

    def project(self, T_wc: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Exact pixels (N, 2) through the current camera, and visibility (N,)."""
        return self.camera.project_visible(self.points_in_camera(T_wc))

    def render(self, T_wc: Pose) -> np.ndarray:
        """The current camera's RGB image (H, W, 3) uint8 at ``T_wc``."""
        from vsgym.envs.render import renderer_for

        if self._renderer is None:
            # the eye-in-hand camera leaves the arm out: TinyRenderer has no culling and
            # would pay for its meshes even out of view
            self._renderer = renderer_for(self.world.client_id, self.camera0, hide=self._hide)
        return self._renderer.render(T_wc, camera=self.camera).rgb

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
        img = None
        if cfg.features == "detected" or image:
            img = self.render(T_wc)
        pixels = None
        if cfg.features == "true":
            uv, visible = self.project(T_wc)
        else:
            det = self._detect(T_wc, img)
            uv, visible, pixels = det.uv, det.found, det.pixels
        if noise and cfg.pixel_noise > 0:
            if rng is None:
                raise ValueError("pixel_noise > 0 needs a generator (rng)")
            uv = uv + rng.normal(0.0, cfg.pixel_noise, uv.shape)
        return Measurement(uv, visible, img, pixels)

    def _detect(self, T_wc: Pose, img: np.ndarray | None):
        if self.config.features == "raster":
            from vsgym.envs.raster import rasterize_discs

            T_ct = invert(T_wc) @ self.world.target_pose
            n = T_ct[:3, 2]  # the discs face the target frame's -z; either sign will do
            # the visible face is half a disc thickness nearer the camera than the point
            centers = transform_points(T_ct, self.world.target.points) - 0.5 * DISC_THICKNESS * n
            return rasterize_discs(self.camera, centers, n, self.world.disc_radius)
        from vsgym.envs.detect import detect_blobs

        return detect_blobs(img, self.palette)
