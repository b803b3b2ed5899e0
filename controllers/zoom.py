"""Heuristic zoom laws: keep the target in the image, and its size within a band.

The zoom of Malis 2003, section 7: zoom out when the object is about to leave the image,
zoom in (or out) to keep its apparent size bounded for a robust feature extraction.
It is the analytic baseline of the learned zoom agent. Pixels scale about the principal
point with the focal length (eq. 3: p - p0 = f (x + s y, r y)), so the law predicts the
image after a focal change f -> c f as p0 + c (p - p0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsgym._checks import finite_scalar, float_array, positive_int
from vsgym._types import FloatArray, Pixels
from vsgym.cameras import ZoomLens

__all__ = ["BorderSizeZoom"]


@dataclass(frozen=True)
class BorderSizeZoom:
    """Zoom out near the image border, zoom to keep the target's size in a band.

    Each call computes, per run, the focal scale c_size that brings the target's size
    (its extent over the image's, the larger of the two axes) back into ``size_band``
    (1 inside the band), and the largest scale c_fit that keeps every point at least
    ``margin`` * min(width, height) pixels from the border. The goal focal is
    f min(c_size, c_fit) (visibility first), and zooming in stops where the points come
    within the wider ``zoom_in_margin`` of the border (a hysteresis, so that a target
    moving towards the border is not zoomed onto it); the focal moves a fraction
    ``gain`` dt of the way there, within the lens' rate and range (``ZoomLens``).

    Args:
        width, height: image size, pixels.
        lens: the zoom lens (focal range and fastest rate, px/s).
        size_band: (low, high) fractions of the image extent, 0 < low <= high <= 1.
        margin: free border as a fraction of min(width, height), in [0, 0.5): nearer,
            the law zooms out.
        zoom_in_margin: the free border zooming in keeps, in [margin, 0.5).
        gain: per-second fraction of the correction, > 0 (capped at one step).
        center: the principal point the law assumes; default the image centre.

    The call signature is ``run_servo``'s ``ZoomControl``: (B, N, 2) pixels seen at
    focal lengths (B,) -> the focal lengths (B,) after ``dt``.
    """

    width: int
    height: int
    lens: ZoomLens
    size_band: tuple[float, float] = (0.3, 0.5)
    margin: float = 0.05
    zoom_in_margin: float = 0.2
    gain: float = 0.5
    center: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        positive_int("width", self.width)
        positive_int("height", self.height)
        if not isinstance(self.lens, ZoomLens):
            raise TypeError(f"lens must be a ZoomLens, got {type(self.lens).__name__}")
        lo, hi = (finite_scalar("size_band", v) for v in self.size_band)
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"size_band must satisfy 0 < low <= high <= 1, got {self.size_band}")
        margin = finite_scalar("margin", self.margin, nonneg=True)
        if margin >= 0.5:
            raise ValueError(f"margin must be in [0, 0.5), got {self.margin}")
        zim = finite_scalar("zoom_in_margin", self.zoom_in_margin)
        if not margin <= zim < 0.5:
            raise ValueError(
                f"zoom_in_margin must be in [margin, 0.5) = [{margin}, 0.5), got {zim}"
            )
        finite_scalar("gain", self.gain, positive=True)
        if self.center is not None:
            float_array("center", self.center, (2,))

    @property
    def _center(self) -> FloatArray:
        if self.center is None:
            return np.array([self.width / 2, self.height / 2])
        return np.asarray(self.center, dtype=float)

    def target_size(self, uv: Pixels) -> FloatArray:
        """(..., N, 2) pixels -> (...,) the target's extent over the image's (larger axis)."""
        uv = float_array("uv", uv, (-1, 2))
        extent = uv.max(axis=-2) - uv.min(axis=-2)
        return np.max(extent / np.array([self.width, self.height]), axis=-1)

    def fit_scale(self, uv: Pixels, margin: float | None = None) -> FloatArray:
        """(...,) largest focal scale keeping every point ``margin`` from the border.

        ``margin`` is a fraction of min(width, height), by default the law's.
        """
        uv = float_array("uv", uv, (-1, 2))
        b = (self.margin if margin is None else margin) * min(self.width, self.height)
        c = self._center
        d = uv - c
        hi = np.array([self.width, self.height]) - b - c  # room towards +u, +v
        lo = c - b  # room towards -u, -v
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(d > 0, hi / d, np.where(d < 0, lo / -d, np.inf))
        return np.maximum(np.min(room, axis=(-2, -1)), 0.0)

    def goal_focal(self, uv: Pixels, focal: FloatArray) -> FloatArray:
        """(B,) focal lengths the law aims at for the current pixels (no rate limit)."""
        size = self.target_size(uv)
        lo, hi = self.size_band
        c = np.minimum(np.clip(size, lo, hi) / np.maximum(size, 1e-12), self.fit_scale(uv))
        c_in = np.maximum(self.fit_scale(uv, self.zoom_in_margin), 1.0)
        return np.asarray(focal, dtype=float) * np.where(c > 1, np.minimum(c, c_in), c)

    def __call__(self, uv: Pixels, focal: FloatArray, dt: float) -> FloatArray:
        """The focal lengths (B,) after ``dt`` seconds, within the lens' range and rate."""
        dt = finite_scalar("dt", dt, positive=True)
        focal = float_array("focal", focal, ())
        step = min(self.gain * dt, 1.0) * (self.goal_focal(uv, focal) - focal)
        step = np.clip(step, -self.lens.max_rate * dt, self.lens.max_rate * dt)
        return np.clip(focal + step, self.lens.f_min, self.lens.f_max)
