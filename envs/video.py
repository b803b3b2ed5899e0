"""Video frames of a servo env: the camera's view beside an outside view of the arm."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vsgym.cameras import PinholeCamera
from vsgym.geometry import make_pose

__all__ = ["grab_frame", "outside_view", "write_video", "OUTSIDE_CAMERA"]

OUTSIDE_CAMERA = PinholeCamera(300.0, 240.0, 240.0, 480, 480)


def _outside_pose() -> np.ndarray:
    """A fixed camera 1.5 m from the arm, looking at its workspace (x right, y down)."""
    eye, at = np.array([0.95, -0.75, 0.8]), np.array([0.3, 0.0, 0.25])
    z = (at - eye) / np.linalg.norm(at - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return make_pose(np.column_stack([x, np.cross(z, x), z]), eye)


def outside_view(env) -> np.ndarray:
    """(480, 480, 3) uint8: the arm, its camera and the target seen by ``OUTSIDE_CAMERA``."""
    return env.unwrapped.view(OUTSIDE_CAMERA, _outside_pose())


def grab_frame(env) -> np.ndarray:
    """(H, W1 + W2, 3) uint8: the env camera's image and the outside view, side by side.

    Uses the env's public images: ``camera_image()`` and ``view(camera, T_wc)``.
    """
    u = env.unwrapped
    view = u.camera_image()
    outside = outside_view(u)
    h = max(view.shape[0], outside.shape[0])
    pad = lambda im: np.pad(im, ((0, h - im.shape[0]), (0, 0), (0, 0)))  # noqa: E731
    return np.concatenate([pad(view), pad(outside)], axis=1)


def write_video(path: str | os.PathLike, frames: list[np.ndarray], fps: int = 30) -> Path:
    """Write frames as .mp4 (ffmpeg) or .gif, atomically."""
    import imageio.v3 as iio

    from vsgym.io import atomic_write

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".mp4", ".gif"):
        raise ValueError(f"video must be .mp4 or .gif, got {path.name!r}")
    if not frames:
        raise ValueError("no frames to write")
    kw = {"fps": fps} if ext == ".mp4" else {"duration": 1000 / fps, "loop": 0}
    return atomic_write(path, lambda tmp: iio.imwrite(tmp, np.stack(frames), extension=ext, **kw))
