"""The zooming-camera experiment of Malis 2003, section 7, in the free-camera simulator.

7 non-coplanar points (target ``malis7``); the reference image is taken at the goal
with f* = 2500 px; the camera starts displaced by t_x = 350 mm, a tilt r_x = 4 deg and a
pan r_y = 17 deg and zooms out to f0 = 1670 px. The invariant control law uses
f_hat = 600 px, the principal point at the image centre and the desired depths as its
depth distribution; the heuristic zoom law (``BorderSizeZoom``) drives the true focal
during the servoing. PAL images, 768 x 576 px.

The paper gives no sign for the rotations: the pan is taken towards the target (-17 deg
about y for a camera displaced along +x), the only choice that keeps it in view.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vsgym._checks import finite_scalar, positive_int
from vsgym._types import FloatArray, Pixels, Pose
from vsgym.cameras import PinholeCamera, ZoomLens
from vsgym.controllers.ibvs import IBVS
from vsgym.controllers.invariant import InvariantFeatures
from vsgym.controllers.zoom import BorderSizeZoom
from vsgym.freecam import ServoResult, run_servo
from vsgym.geometry import invert, make_pose, transform_points
from vsgym.targets import Target, get_target

__all__ = ["Malis2003Config", "Malis2003Result", "start_pose", "run_malis2003"]


@dataclass(frozen=True)
class Malis2003Config:
    """Parameters of the experiment (pixels, metres, degrees as named).

    Attributes:
        width, height: image size (PAL).
        f_star: focal of the reference image; f0: focal at the start; f_hat: the law's.
        t_x: start translation along x (m); r_x, r_y: tilt and pan (deg, camera frame).
        lens: the zoom lens (range, px per time step).
        size_band, margin, zoom_in_margin, zoom_gain: the zoom law (``BorderSizeZoom``).
        gain: lambda of v = -lambda L_hat^+ (s - s*).
        max_iter: iteration limit; zoom: run the zoom law (False: fixed f0).
    """

    width: int = 768
    height: int = 576
    f_star: float = 2500.0
    f0: float = 1670.0
    f_hat: float = 600.0
    t_x: float = 0.35
    r_x: float = 4.0
    r_y: float = -17.0
    lens: ZoomLens = field(default_factory=lambda: ZoomLens(450.0, 3600.0, 100.0))
    size_band: tuple[float, float] = (0.45, 0.6)
    margin: float = 0.05
    zoom_in_margin: float = 0.2
    zoom_gain: float = 0.5
    gain: float = 0.1
    max_iter: int = 2000
    zoom: bool = True

    def __post_init__(self) -> None:
        positive_int("width", self.width)
        positive_int("height", self.height)
        for name in ("f_star", "f0", "f_hat", "gain"):
            finite_scalar(name, getattr(self, name), positive=True)
        for name in ("t_x", "r_x", "r_y"):
            finite_scalar(name, getattr(self, name))
        positive_int("max_iter", self.max_iter)
        if not self.lens.contains(self.f0):
            lens = f"[{self.lens.f_min}, {self.lens.f_max}]"
            raise ValueError(f"f0={self.f0} is outside the lens range {lens}")


@dataclass
class Malis2003Result:
    """The run (``result``, recorded), the true camera at the start and the reference image."""

    config: Malis2003Config
    result: ServoResult
    camera: PinholeCamera
    uv_star: Pixels
    points_left_image: bool

    @property
    def focal(self) -> FloatArray:
        """(T+1,) true focal per frame (constant f0 without zoom)."""
        if self.result.focal is not None:
            return self.result.focal[: self.result.iterations[0] + 1, 0]
        return np.full(self.result.iterations[0] + 1, self.camera.f)

    def summary(self) -> dict:
        """The numbers the command prints and writes."""
        r = self.result
        t0, a0 = r.pose_errors[0, 0]
        return {
            "experiment": "malis2003",
            "status": str(r.status[0]),
            "converged": bool(r.converged[0]),
            "iterations": int(r.iterations[0]),
            "f_star_px": self.config.f_star,
            "f0_px": self.config.f0,
            "f_hat_px": self.config.f_hat,
            "final_focal_px": float(self.focal[-1]),
            "min_focal_px": float(self.focal.min()),
            "max_focal_px": float(self.focal.max()),
            "zoom": self.config.zoom,
            "points_left_image": self.points_left_image,
            "initial_translation_error_m": float(t0),
            "initial_rotation_error_deg": float(np.rad2deg(a0)),
            "final_translation_error_m": float(r.translation_error[0]),
            "final_rotation_error_deg": float(np.rad2deg(r.rotation_error[0])),
        }


def start_pose(target: Target, config: Malis2003Config) -> Pose:
    """The start pose T_tc: translation t_x, then pan r_y and tilt r_x of a pan-tilt head."""
    R = Rotation.from_euler("YX", [config.r_y, config.r_x], degrees=True).as_matrix()
    return target.desired_pose @ make_pose(R, [config.t_x, 0.0, 0.0])


def run_malis2003(config: Malis2003Config | None = None) -> Malis2003Result:
    """Run the section-7 experiment; see the module docstring."""
    config = Malis2003Config() if config is None else config
    target = get_target("malis7")
    w, h = config.width, config.height
    reference = PinholeCamera(config.f_star, w / 2, h / 2, w, h)
    X_star = transform_points(invert(target.desired_pose), target.points)
    uv_star, _ = reference.project(X_star)
    nominal = PinholeCamera(config.f_hat, w / 2, h / 2, w, h)
    controller = IBVS(
        InvariantFeatures(nominal), uv_star, X_star[:, 2], gain=config.gain, depth="desired"
    )
    camera = PinholeCamera(config.f0, w / 2, h / 2, w, h, zoom=config.lens)
    law = BorderSizeZoom(
        w,
        h,
        config.lens,
        size_band=config.size_band,
        margin=config.margin,
        zoom_in_margin=config.zoom_in_margin,
        gain=config.zoom_gain,
    )
    result = run_servo(
        controller,
        camera,
        target,
        start_pose(target, config),
        max_iter=config.max_iter,
        zoom=law if config.zoom else None,
    )
    uv = result.uv[: result.iterations[0] + 1, 0]
    left = not bool(np.all(camera.in_image(uv)))
    return Malis2003Result(config, result, camera, uv_star, left)
