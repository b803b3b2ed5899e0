"""Fast detection: the target's discs rasterized through the camera model, no rendering.

Training needs millions of detections, and rendering dominates a step. Detection on a
rendered image takes the mean centre of the pixels that show each disc; this module
finds the same pixels directly: a pixel belongs to a disc when the ray through its
centre hits the disc (ray-plane intersection), over the disc's bounding box clipped to
the image. Pixel quantization and border truncation are the rendered image's; lighting,
the rasterizer's polygonal discs and occlusions between discs are left out. A test
checks that the centroid errors of both paths have the same statistics across apparent
sizes. Pure numpy.

With motion blur (``SensorConfig.exposure`` > 0), ``blurred_raster_image`` draws the
discs at each sub-frame of the exposure and averages them into an RGB image (the
palette at the rendered discs' brightness on the rendered white background), and
``detect_blurred_discs`` runs the colour detector of the rendered path on it.
"""

from __future__ import annotations

import numpy as np

from vsgym.cameras import Camera
from vsgym.envs.detect import Detection

__all__ = ["rasterize_discs", "blurred_raster_image", "detect_blurred_discs", "RASTER_SHADE"]

_BOUNDARY = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)


def _pixel_boxes(camera: Camera, C: np.ndarray, n: np.ndarray, r: float) -> np.ndarray:
    """(K, 4) pixel index ranges [i0, i1, j0, j1) that may show each disc (empty if none)."""
    e = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = np.cross(n, e)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(n, a)
    # a slightly larger circle, so that no pixel centre near the rim is missed
    cos, sin = np.cos(_BOUNDARY)[None, :, None], np.sin(_BOUNDARY)[None, :, None]
    rim = C[:, None] + 1.05 * r * (cos * a[:, None] + sin * b[:, None])
    uv, valid = camera.project(rim.reshape(-1, 3))
    uv, valid = uv.reshape(len(C), -1, 2), valid.reshape(len(C), -1)
    boxes = np.zeros((len(C), 4), dtype=int)
    ok = valid.all(axis=1)  # a disc crossing the model's domain has no reliable image
    if ok.any():
        lo = np.floor(uv[ok].min(axis=1)).astype(int)
        hi = np.ceil(uv[ok].max(axis=1)).astype(int)
        boxes[ok] = np.stack(
            [
                np.maximum(lo[:, 1], 0),
                np.minimum(hi[:, 1], camera.height),
                np.maximum(lo[:, 0], 0),
                np.minimum(hi[:, 0], camera.width),
            ],
            axis=1,
        )
    return boxes


def _inside_pixels(
    camera: Camera, C: np.ndarray, n: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Owner disc (M,) and pixel centres (M, 2) of the pixels whose ray hits a disc, or None."""
    grids, owner = [], []
    for idx, (i0, i1, j0, j1) in enumerate(_pixel_boxes(camera, C, n, radius)):
        if i1 > i0 and j1 > j0:
            jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
            grids.append(np.stack([jj.ravel(), ii.ravel()], axis=-1))
            owner.append(np.full(grids[-1].shape[0], idx))
    if not grids:
        return None
    pix = np.concatenate(grids) + 0.5
    owner = np.concatenate(owner)
    rays, valid = camera.lift(pix)
    Co, no = C[owner], n[owner]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", Co, no) / np.einsum("ij,ij->i", rays, no)
        d = t[:, None] * rays - Co
        inside = valid & (t > 0) & (np.einsum("ij,ij->i", d, d) <= radius * radius)
    return owner[inside], pix[inside]


def _discs(centers: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    C = np.asarray(centers, dtype=float)
    return C, np.array(np.broadcast_to(np.asarray(normals, dtype=float), C.shape))


def rasterize_discs(
    camera: Camera,
    centers: np.ndarray,
    normals: np.ndarray,
    radius: float,
    *,
    min_pixels: int = 3,
) -> Detection:
    """Detect discs as a rendered image would show them, without rendering.

    Args:
        camera: the true camera (pinhole or unified).
        centers: (K, 3) centres of the discs' visible faces, camera frame, metres.
        normals: (K, 3) or (3,) unit normals of the discs (either orientation).
        radius: radius of every disc, metres.
        min_pixels: fewest pixels for a disc to count as found (as for ``detect_blobs``).

    Returns:
        A ``Detection`` like ``detect_blobs``': the mean centre (j + 0.5, i + 0.5) of the
        pixels whose ray hits each disc, found flags and pixel counts.
    """
    C, n = _discs(centers, normals)
    k = len(C)
    uv = np.full((k, 2), np.nan)
    hits = _inside_pixels(camera, C, n, radius)
    if hits is None:
        return Detection(uv, np.zeros(k, bool), np.zeros(k, dtype=int))
    who, pix = hits
    pixels = np.bincount(who, minlength=k)
    found = pixels >= min_pixels
    with np.errstate(invalid="ignore", divide="ignore"):
        for axis in (0, 1):
            uv[:, axis] = np.bincount(who, weights=pix[:, axis], minlength=k) / pixels
    uv[~found] = np.nan
    return Detection(uv, found, pixels)


RASTER_SHADE = 0.6
"""Brightness of a disc facing the camera in a rendered image (its colour's largest
channel is about 153 of 255 under PyBullet's default light, measured): the blurred
raster image draws the palette colours at this brightness."""
BACKGROUND = np.array([255.0, 255.0, 255.0])
"""The rendered background behind the target (PyBullet's empty scene is white)."""


def blurred_raster_image(
    cameras: list[Camera],
    centers: list[np.ndarray],
    normals: list[np.ndarray],
    radius: float,
    palette: np.ndarray,
) -> tuple[np.ndarray, tuple[int, int]]:
    """The discs' image integrated over an exposure: the mean of K rasterized sub-frames.

    Sub-frame k shows disc i through ``cameras[k]`` at ``centers[k][i]``; a pixel's colour
    is the background mixed with each disc's colour (``palette`` x ``RASTER_SHADE``) in
    proportion to the fraction of sub-frames in which the ray through its centre hits
    that disc (overlaps between discs add, clipped: occlusions are left out, as in
    ``rasterize_discs``). Only the box that some disc covers is drawn.

    Args:
        cameras: the camera of each sub-frame (its focal may change during the exposure).
        centers: per sub-frame, (N, 3) centres of the discs' visible faces, camera frame.
        normals: per sub-frame, (N, 3) or (3,) unit normals of the discs.
        radius: radius of every disc, metres.
        palette: (N, 3) uint8 colours of the discs.

    Returns:
        The RGB uint8 image of the box and its top-left pixel (row, column) in the image;
        a (0, 0, 3) image where no disc is in view.

    Raises:
        ValueError: no sub-frame, or lists of different lengths.
    """
    if not cameras or not len(cameras) == len(centers) == len(normals):
        raise ValueError(
            f"one camera, centre set and normal set per sub-frame (at least one), got "
            f"{len(cameras)}, {len(centers)} and {len(normals)}"
        )
    n_discs = len(palette)
    hits = []
    for camera, C, n in zip(cameras, centers, normals, strict=True):
        h = _inside_pixels(camera, *_discs(C, n), radius)
        if h is not None and len(h[0]):
            hits.append((h[0], np.floor(h[1]).astype(np.intp)))  # (column, row) of each pixel
    if not hits:
        return np.zeros((0, 0, 3), np.uint8), (0, 0)
    lo = np.min([ji.min(axis=0) for _, ji in hits], axis=0)
    hi = np.max([ji.max(axis=0) for _, ji in hits], axis=0)
    coverage = np.zeros((n_discs, hi[1] - lo[1] + 1, hi[0] - lo[0] + 1))
    for who, ji in hits:  # a (disc, pixel) pair appears once per sub-frame: += is exact
        coverage[who, ji[:, 1] - lo[1], ji[:, 0] - lo[0]] += 1.0
    coverage /= len(cameras)
    colors = RASTER_SHADE * np.asarray(palette, dtype=float)
    free = 1.0 - np.minimum(coverage.sum(axis=0), 1.0)
    rgb = free[..., None] * BACKGROUND + np.einsum("khw,kc->hwc", coverage, colors)
    return np.rint(np.clip(rgb, 0, 255)).astype(np.uint8), (int(lo[1]), int(lo[0]))


def detect_blurred_discs(
    cameras: list[Camera],
    centers: list[np.ndarray],
    normals: list[np.ndarray],
    radius: float,
    palette: np.ndarray,
    *,
    min_pixels: int = 3,
) -> Detection:
    """``detect_blobs`` on ``blurred_raster_image``: the raster path with motion blur.

    The colour detector thresholds saturation, so a pixel that a disc covers for less
    than about 60 % of the exposure (its colour at ``RASTER_SHADE`` on white) is not that
    disc's: a disc smeared over about 1.5 times its diameter fades out (measured: a 12 px
    disc is found after 16 px of motion, lost after 18).
    """
    from vsgym.envs.detect import detect_blobs

    img, (r0, c0) = blurred_raster_image(cameras, centers, normals, radius, palette)
    k = len(palette)
    if img.size == 0:
        return Detection(np.full((k, 2), np.nan), np.zeros(k, bool), np.zeros(k, dtype=int))
    det = detect_blobs(img, palette, min_pixels=min_pixels)
    return Detection(det.uv + [c0, r0], det.found, det.pixels)
