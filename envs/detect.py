"""Colour-blob detection: one sub-pixel centroid per palette colour in an RGB image.

Each target point is a disc of a distinct saturated colour. Under PyBullet's lighting a
surface keeps its hue while its brightness changes, so pixels are classified by hue,
with a chroma and saturation threshold that leaves the grey or white board, the arm and
the background unclassified. The classification is one lookup in a table indexed by the
colour quantized to 6 bits per channel (built once per palette), the centroids one pass
of ``np.bincount`` over the classified pixels. Pure numpy: no pybullet here.

Pixel convention: pixel (i, j) (row i, column j) has its centre at (u, v) = (j + 0.5,
i + 0.5), as for ``PinholeCamera.project``.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vsgym._checks import finite_scalar, positive_int

__all__ = ["Detection", "detect_blobs", "PALETTE", "PALETTE_RGBA", "palette_hues"]


def _make_palette(n: int) -> np.ndarray:
    rgb = [colorsys.hsv_to_rgb(k / n, 1.0, 1.0) for k in range(n)]
    out = np.round(np.array(rgb) * 255).astype(np.uint8)
    out.flags.writeable = False
    return out


PALETTE: np.ndarray = _make_palette(8)
"""(8, 3) uint8: fully saturated colours at hues 0, 45, ..., 315 degrees (red, amber,
chartreuse, spring green, cyan, azure, violet, rose), the colours of target points
0..7 for ``detect_blobs``."""

PALETTE_RGBA: np.ndarray = np.concatenate([PALETTE / 255.0, np.ones((len(PALETTE), 1))], axis=1)
"""(8, 4) float RGBA in [0, 1] of ``PALETTE``, for PyBullet's ``rgbaColor``."""
PALETTE_RGBA.flags.writeable = False

_BITS = 6  # colour quantization of the lookup table, per channel


@dataclass(frozen=True)
class Detection:
    """Blobs found in one image, one entry per palette colour.

    Attributes:
        uv: (K, 2) sub-pixel centroids in pixels (pixel (i, j) has its centre at
            (j + 0.5, i + 0.5)); NaN where the colour was not found.
        found: (K,) whether the colour covers at least ``min_pixels`` pixels.
        pixels: (K,) number of pixels of each colour.
    """

    uv: np.ndarray
    found: np.ndarray
    pixels: np.ndarray


def palette_hues(palette: np.ndarray) -> np.ndarray:
    """Hues (radians, in [0, 2 pi)) of uint8 RGB colours (K, 3).

    Raises:
        ValueError: a colour is not saturated enough to have a reliable hue.
    """
    palette = _check_palette(palette)
    hue, sat, chroma = _hsc(palette.astype(np.float64))
    bad = (sat < 0.5) | (chroma < 64)
    if np.any(bad):
        raise ValueError(
            f"palette colours must be saturated (saturation >= 0.5, chroma >= 64); "
            f"colour(s) {np.flatnonzero(bad).tolist()} = {palette[bad].tolist()} are not"
        )
    return hue


def _check_palette(palette: np.ndarray) -> np.ndarray:
    arr = np.asarray(palette)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"palette must have shape (K, 3) with K >= 1, got {arr.shape}")
    if arr.dtype != np.uint8:
        raise TypeError(f"palette must be uint8 RGB, got dtype {arr.dtype}")
    return arr


def _hsc(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (radians), saturation and chroma of float RGB (..., 3) in [0, 255]."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx, mn = rgb.max(axis=-1), rgb.min(axis=-1)
    chroma = mx - mn
    c = np.where(chroma > 0, chroma, 1.0)
    # the hexagonal hue of HSV: unchanged when shading scales the colour
    sector = np.where(
        mx == r, np.mod((g - b) / c, 6.0), np.where(mx == g, (b - r) / c + 2.0, (r - g) / c + 4.0)
    )
    hue = sector * (np.pi / 3.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sat = np.where(mx > 0, chroma / np.where(mx > 0, mx, 1.0), 0.0)
    return hue, sat, chroma


def _angle_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Absolute difference of angles (radians), in [0, pi]."""
    return np.abs(np.mod(a - b + np.pi, 2 * np.pi) - np.pi)


@lru_cache(maxsize=16)
def _label_table(
    palette_bytes: bytes, min_saturation: float, min_chroma: float, hue_tolerance: float
) -> np.ndarray:
    """Label of every quantized colour: palette index, or K for 'no target colour'."""
    palette = np.frombuffer(palette_bytes, dtype=np.uint8).reshape(-1, 3)
    hues = palette_hues(palette)
    levels = (np.arange(1 << _BITS) + 0.5) * (256 >> _BITS)
    r, g, b = np.meshgrid(levels, levels, levels, indexing="ij")
    hue, sat, chroma = _hsc(np.stack([r, g, b], axis=-1).reshape(-1, 3))
    gap = _angle_gap(hue[:, None], hues[None, :])  # (M, K)
    label = np.argmin(gap, axis=1)
    ok = (sat >= min_saturation) & (chroma >= min_chroma) & (gap.min(axis=1) <= hue_tolerance)
    return np.where(ok, label, len(palette)).astype(np.uint8 if len(palette) < 255 else np.intp)


def _default_tolerance(hues: np.ndarray) -> float:
    """Half the smallest angular gap between palette hues (pi for a single colour)."""
    if len(hues) == 1:
        return np.pi
    gaps = _angle_gap(hues[:, None], hues[None, :])
    np.fill_diagonal(gaps, np.inf)
    return 0.5 * float(gaps.min())


def detect_blobs(
    rgb: np.ndarray,
    palette: np.ndarray = PALETTE,
    *,
    min_pixels: int = 3,
    min_saturation: float = 0.5,
    min_chroma: float = 40.0,
    hue_tolerance: float | None = None,
) -> Detection:
    """Centroid of the pixels of each palette colour, classified by hue.

    A pixel belongs to colour k when its saturation (max - min) / max and its chroma
    max - min (0..255) pass the thresholds and its hue is within ``hue_tolerance`` of
    colour k's hue (and nearer to it than to any other). The centroid of colour k is
    the mean pixel centre of all its pixels: each colour is assumed to be one disc.

    Args:
        rgb: (H, W, 3) uint8 image (an (H, W, 4) RGBA image is accepted, alpha ignored).
        palette: (K, 3) uint8 saturated colours, one per target point (default ``PALETTE``).
        min_pixels: fewest pixels for a colour to count as found.
        min_saturation: smallest saturation of a target pixel, in (0, 1].
        min_chroma: smallest chroma of a target pixel, in (0, 255].
        hue_tolerance: largest hue difference (radians) to a palette colour; default half
            the smallest gap between palette hues (22.5 degrees for ``PALETTE``).

    Returns:
        The ``Detection``: centroids (NaN where not found), found flags, pixel counts.

    Raises:
        TypeError: ``rgb`` or ``palette`` is not uint8.
        ValueError: bad shapes, an unsaturated palette colour, or thresholds out of range.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"rgb must have shape (H, W, 3) or (H, W, 4), got {img.shape}")
    if img.dtype != np.uint8:
        raise TypeError(f"rgb must be a uint8 image, got dtype {img.dtype}")
    palette = _check_palette(palette)
    min_pixels = positive_int("min_pixels", min_pixels)
    min_saturation = finite_scalar("min_saturation", min_saturation, positive=True)
    if min_saturation > 1:
        raise ValueError(f"min_saturation must be in (0, 1], got {min_saturation}")
    min_chroma = finite_scalar("min_chroma", min_chroma, positive=True)
    if hue_tolerance is None:
        hue_tolerance = _default_tolerance(palette_hues(palette))
    hue_tolerance = finite_scalar("hue_tolerance", hue_tolerance, positive=True)

    table = _label_table(palette.tobytes(), min_saturation, min_chroma, hue_tolerance)
    K = len(palette)
    W = img.shape[1]
    shift = 8 - _BITS
    # per channel, widened first: faster than shifting the (often strided) image at once
    index = (img[..., 0].astype(np.uint32) >> shift) << (2 * _BITS)
    index |= (img[..., 1].astype(np.uint32) >> shift) << _BITS
    index |= img[..., 2] >> shift
    labels = np.take(table, index).reshape(-1)
    hit = np.flatnonzero(labels < K)
    lab = labels[hit].astype(np.intp)
    counts = np.bincount(lab, minlength=K)[:K]
    rows, cols = np.divmod(hit, W)
    sum_u = np.bincount(lab, weights=cols, minlength=K)[:K]
    sum_v = np.bincount(lab, weights=rows, minlength=K)[:K]
    found = counts >= min_pixels
    uv = np.full((K, 2), np.nan)
    n = counts[found]
    uv[found, 0] = sum_u[found] / n + 0.5
    uv[found, 1] = sum_v[found] / n + 0.5
    return Detection(uv=uv, found=found, pixels=counts)
