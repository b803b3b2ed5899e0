"""Fast detection: the target's discs rasterized through the camera model, no rendering.

Training needs millions of detections, and rendering dominates a step. Detection on a
rendered image takes the mean centre of the pixels that show each disc; this module
finds the same pixels directly: a pixel belongs to a disc when the ray through its
centre hits the disc (ray-plane intersection), over the disc's bounding box clipped to
the image. Pixel quantization and border truncation are the rendered image's; lighting,
the rasterizer's polygonal discs and occlusions between discs are left out. A test
checks that the centroid errors of both paths have the same statistics across apparent
sizes. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from vsgym.cameras import Camera
from vsgym.envs.detect import Detection

__all__ = ["rasterize_discs"]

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
    C = np.asarray(centers, dtype=float)
    n = np.array(np.broadcast_to(np.asarray(normals, dtype=float), C.shape))
    k = len(C)
    grids, owner = [], []
    for idx, (i0, i1, j0, j1) in enumerate(_pixel_boxes(camera, C, n, radius)):
        if i1 > i0 and j1 > j0:
            jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
            grids.append(np.stack([jj.ravel(), ii.ravel()], axis=-1))
            owner.append(np.full(grids[-1].shape[0], idx))
    uv = np.full((k, 2), np.nan)
    if not grids:
        return Detection(uv, np.zeros(k, bool), np.zeros(k, dtype=int))
    pix = np.concatenate(grids) + 0.5
    owner = np.concatenate(owner)
    rays, valid = camera.lift(pix)
    Co, no = C[owner], n[owner]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", Co, no) / np.einsum("ij,ij->i", rays, no)
        d = t[:, None] * rays - Co
        inside = valid & (t > 0) & (np.einsum("ij,ij->i", d, d) <= radius * radius)
    who = owner[inside]
    pixels = np.bincount(who, minlength=k)
    found = pixels >= min_pixels
    with np.errstate(invalid="ignore", divide="ignore"):
        for axis in (0, 1):
            uv[:, axis] = np.bincount(who, weights=pix[inside, axis], minlength=k) / pixels
    uv[~found] = np.nan
    return Detection(uv, found, pixels)
