"""Camera models: pinhole (with zoom), Brown-Conrady distortion, unified central model (fisheye).

All are pure numpy, immutable, and batched over points: every method takes arrays of
shape ``(..., N, 3)`` or ``(..., N, 2)`` with any leading batch dimensions. Each model
exposes its projection Jacobian (``projection_jacobian``, ``pixel_jacobian``) and the
interaction matrix of its normalized image points (``point_interaction``), so that the
feature sets never test camera types; ``CAMERA_TYPES`` registers the models by name.
The models share ``_Intrinsics`` and stay side by side in this one file (over 500 lines
for that reason): a new model is a class here and a ``CAMERA_TYPES`` entry.

Conventions: camera frame x right, y down, z forward; pixels (u, v) with u along the
image rows (right) and v down; the intrinsic matrix is the one of Malis 2003, eq. (3)::

    K = [[f, skew * f, u0],
         [0, aspect * f, v0],
         [0, 0,          1]]

A point that does not project (behind a pinhole, outside the unified model's domain)
is reported by the returned mask; its pixel entries are NaN so that a caller who
ignores the mask fails loudly instead of servoing on garbage.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from vsgym._checks import all_true, choice, finite_scalar, float_array, positive_int
from vsgym._types import FloatArray, Mask, Matrix3, Normalized, Pixels, Points3, Rays
from vsgym.geometry import skew as skew_matrix

__all__ = [
    "BrownConradyCamera",
    "PinholeCamera",
    "UnifiedCamera",
    "ZoomLens",
    "Camera",
    "CAMERA_TYPES",
    "CameraType",
    "make_camera",
    "interaction_from_projection_jacobian",
    "perspective_point_interaction",
]


def interaction_from_projection_jacobian(J: FloatArray, X: Points3) -> FloatArray:
    """Stack dF/dX (X) [-I, skew(X)]: the interaction matrix of any feature F(X) of a point.

    Args:
        J: (..., N, k, 3) Jacobians of the per-point feature with respect to X.
        X: (..., N, 3) camera-frame points.

    Returns:
        (..., k N, 6) matrix, since dX/dt = -v - omega x X = [-I, skew(X)] (v, omega).
    """
    M = np.concatenate([np.broadcast_to(-np.eye(3), X.shape[:-1] + (3, 3)), skew_matrix(X)], -1)
    L = J @ M
    return L.reshape(L.shape[:-3] + (-1, 6))


def perspective_point_interaction(m: Normalized, Z: FloatArray) -> FloatArray:
    """Interaction matrices of perspective image points (Chaumette & Hutchinson 2006, eq. 11).

    For a point of normalized coordinates (x, y) at depth Z::

        L_x = [-1/Z,    0, x/Z,    x y, -(1 + x^2),  y]
        L_y = [   0, -1/Z, y/Z, 1 + y^2,      -x y, -x]

    Args:
        m: (..., N, 2) normalized coordinates.
        Z: (..., N) depths along the optical axis, metres (> 0).

    Returns:
        (..., 2N, 6) matrix, rows (x_1, y_1, x_2, y_2, ...), columns (v, omega) in the
        camera frame.
    """
    m = float_array("m", m, (-1, 2))
    Z = np.asarray(Z, dtype=float)
    x, y = m[..., 0], m[..., 1]
    iz = 1.0 / Z
    zero = np.zeros_like(x)
    Lx = np.stack([-iz + zero, zero, x * iz, x * y, -(1 + x * x), y], axis=-1)
    Ly = np.stack([zero, -iz + zero, y * iz, 1 + y * y, -x * y, -x], axis=-1)
    L = np.stack([Lx, Ly], axis=-2)  # (..., N, 2, 6)
    return L.reshape(L.shape[:-3] + (-1, 6))


@dataclass(frozen=True)
class ZoomLens:
    """Limits of a zoom lens, in pixels: focal range and the fastest focal change.

    Args:
        f_min: shortest focal length (widest view), pixels.
        f_max: longest focal length, pixels.
        max_rate: largest |df/dt| in pixels per second (``inf`` for an instant zoom).
    """

    f_min: float
    f_max: float
    max_rate: float = math.inf

    def __post_init__(self) -> None:
        f_min = finite_scalar("f_min", self.f_min, positive=True)
        f_max = finite_scalar("f_max", self.f_max, positive=True)
        if f_max < f_min:
            raise ValueError(f"f_max must be >= f_min, got f_min={f_min}, f_max={f_max}")
        rate = float(self.max_rate)
        if math.isnan(rate) or rate <= 0:
            raise ValueError(f"max_rate must be > 0 (inf allowed), got {self.max_rate!r}")
        object.__setattr__(self, "f_min", f_min)
        object.__setattr__(self, "f_max", f_max)
        object.__setattr__(self, "max_rate", rate)

    def contains(self, f: float) -> bool:
        """Whether the focal length ``f`` lies within the lens' range."""
        return self.f_min <= f <= self.f_max

    def step(self, f: float, rate: float, dt: float) -> float:
        """Focal length after commanding ``rate`` (px/s) for ``dt`` seconds from ``f``.

        The rate is clipped to ``max_rate`` and the result to ``[f_min, f_max]``.
        """
        rate = finite_scalar("zoom rate", rate)
        dt = finite_scalar("dt", dt, nonneg=True)
        rate = float(np.clip(rate, -self.max_rate, self.max_rate))
        return float(np.clip(f + rate * dt, self.f_min, self.f_max))


@dataclass(frozen=True)
class _Intrinsics:
    """Intrinsic parameters and image geometry shared by the camera models."""

    f: float
    u0: float
    v0: float
    width: int
    height: int
    aspect: float = dataclasses.field(default=1.0, kw_only=True)
    skew: float = dataclasses.field(default=0.0, kw_only=True)
    zoom: ZoomLens | None = dataclasses.field(default=None, kw_only=True)

    parameter_names: ClassVar[tuple[str, ...]] = ("f", "aspect", "skew", "u0", "v0")
    """The model's parameters, in the order of the robustness module's g."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "f", finite_scalar("f", self.f, positive=True))
        set_(self, "u0", finite_scalar("u0", self.u0))
        set_(self, "v0", finite_scalar("v0", self.v0))
        set_(self, "width", positive_int("width", self.width))
        set_(self, "height", positive_int("height", self.height))
        set_(self, "aspect", finite_scalar("aspect", self.aspect, positive=True))
        set_(self, "skew", finite_scalar("skew", self.skew))
        if self.zoom is not None:
            if not isinstance(self.zoom, ZoomLens):
                raise TypeError(f"zoom must be a ZoomLens or None, got {type(self.zoom).__name__}")
            if not self.zoom.contains(self.f):
                raise ValueError(
                    f"f={self.f} is outside the zoom range [{self.zoom.f_min}, {self.zoom.f_max}]"
                )

    # --- intrinsics -------------------------------------------------------------------
    @property
    def K(self) -> Matrix3:  # noqa: N802 (the papers' name)
        """The 3x3 intrinsic matrix of Malis 2003 eq. (3)."""
        return np.array(
            [
                [self.f, self.skew * self.f, self.u0],
                [0.0, self.aspect * self.f, self.v0],
                [0.0, 0.0, 1.0],
            ]
        )

    def to_pixels(self, m: Normalized) -> Pixels:
        """Map normalized coordinates (x, y) to pixels: p = K (x, y, 1)."""
        return self._to_pixels(float_array("m", m, (-1, 2), finite=False))

    def _to_pixels(self, m: Normalized) -> Pixels:
        """``to_pixels`` of a checked float array (the kernel, no validation)."""
        # u = f (x + skew y) + u0 and v = (aspect f) y + v0, both columns at once
        uv = m.copy()
        uv[..., 0] += self.skew * m[..., 1]
        uv *= self._pixel_scale
        uv += self._principal_point
        return uv

    @functools.cached_property
    def _pixel_scale(self) -> FloatArray:
        return np.array([self.f, self.aspect * self.f])

    @functools.cached_property
    def _principal_point(self) -> FloatArray:
        return np.array([self.u0, self.v0])

    @functools.cached_property
    def _image_size(self) -> FloatArray:
        return np.array([self.width, self.height], dtype=float)

    def normalize(self, uv: Pixels) -> Normalized:
        """Map pixels to normalized coordinates: the first two entries of K^-1 (u, v, 1)."""
        uv = float_array("uv", uv, (-1, 2), finite=False)
        y = (uv[..., 1] - self.v0) / (self.aspect * self.f)
        x = (uv[..., 0] - self.u0) / self.f - self.skew * y
        return np.stack([x, y], axis=-1)

    def in_image(self, uv: Pixels) -> Mask:
        """Whether pixels lie inside the image rectangle [0, width] x [0, height]."""
        return self._in_image(float_array("uv", uv, (-1, 2), finite=False))

    def _in_image(self, uv: Pixels) -> Mask:
        with np.errstate(invalid="ignore"):  # NaN pixels are outside
            return self._inside(uv)

    def _inside(self, uv: Pixels) -> Mask:
        """``_in_image`` of pixels without NaN (no error state to silence)."""
        inside = (uv >= 0) & (uv <= self._image_size)
        return inside[..., 0] & inside[..., 1]

    # --- zoom -------------------------------------------------------------------------
    def with_focal(self, f: float):
        """A copy of this camera with focal length ``f`` (checked against the zoom range)."""
        return dataclasses.replace(self, f=f)

    def zoomed(self, rate: float, dt: float):
        """A copy after commanding a focal rate ``rate`` (px/s) for ``dt`` seconds.

        Raises:
            ValueError: the camera has no zoom lens.
        """
        if self.zoom is None:
            raise ValueError("this camera has a fixed focal length (zoom=None)")
        return self.with_focal(self.zoom.step(self.f, rate, dt))

    # --- fields of view ---------------------------------------------------------------
    def _angle_from_axis(self, m: Normalized) -> FloatArray:
        rays, valid = self._lift_normalized(m)
        angle = np.arccos(np.clip(rays[..., 2], -1.0, 1.0))
        return np.where(valid, angle, self._max_angle)

    @property
    def fov(self) -> tuple[float, float]:
        """Horizontal and vertical fields of view (radians) through the principal point.

        Measured between the rays of the image borders; a border pixel outside the
        model's valid region counts as the model's widest ray.
        """
        edges = np.array(
            [[0.0, self.v0], [self.width, self.v0], [self.u0, 0.0], [self.u0, self.height]]
        )
        a = self._angle_from_axis(self.normalize(edges))
        return float(a[0] + a[1]), float(a[2] + a[3])

    # --- model-specific hooks ---------------------------------------------------------
    @property
    def _max_angle(self) -> float:
        """Widest angle from the optical axis that the model images (radians)."""
        return math.pi / 2

    def _lift_normalized(self, m: Normalized) -> tuple[Rays, Mask]:
        raise NotImplementedError

    def lift(self, uv: Pixels) -> tuple[Rays, Mask]:
        """Back-project pixels to unit vectors on the projection sphere (camera frame).

        Returns:
            rays: (..., N, 3) unit vectors; NaN where ``valid`` is False.
            valid: (..., N) whether the pixel is the image of a ray of the model.
        """
        return self._lift_normalized(self.normalize(uv))

    def project(self, X: Points3) -> tuple[Pixels, Mask]:
        """Project camera-frame points to pixels.

        Returns:
            uv: (..., N, 2) pixels; NaN where ``valid`` is False.
            valid: (..., N) whether the point lies in the model's projection domain
                (it may still fall outside the image: see ``visible``).
        """
        m, valid = self._project_normalized(float_array("X", X, (-1, 3)))
        return self._to_pixels(m), valid

    def project_normalized(self, X: Points3) -> tuple[Normalized, Mask]:
        """Project camera-frame points to normalized coordinates m (K^-1 p); see ``project``."""
        return self._project_normalized(float_array("X", X, (-1, 3)))

    def _project_normalized(self, X: Points3) -> tuple[Normalized, Mask]:
        """``project_normalized`` of a checked float array (the model's kernel)."""
        raise NotImplementedError

    def visible(self, X: Points3) -> Mask:
        """Whether camera-frame points project into the image."""
        return self.project_visible(X)[1]

    def project_visible(self, X: Points3) -> tuple[Pixels, Mask]:
        """``project(X)`` and ``visible(X)`` in one pass: pixels (..., N, 2) and (..., N) mask."""
        return self._project_visible(float_array("X", X, (-1, 3)))

    def _project_visible(self, X: Points3) -> tuple[Pixels, Mask]:
        """``project_visible`` of a checked float array (the kernel of the step loops)."""
        m, valid = self._project_normalized(X)
        uv = self._to_pixels(m)
        if all_true(valid):  # no NaN pixel: _in_image without its error state
            return uv, self._inside(uv)
        return uv, valid & self._in_image(uv)

    def depth(self, X: Points3) -> FloatArray:
        """The model's depth of camera-frame points: the scale that maps a ray back to X."""
        raise NotImplementedError

    def ray_to_point(self, m: Normalized, depth: FloatArray) -> Points3:
        """Camera-frame points from normalized coordinates and the model's depth."""
        raise NotImplementedError

    def valid_image(self, uv: Pixels) -> Mask:
        """Whether pixels are inside the image and are images of rays of the model."""
        return self.in_image(uv) & self.lift(uv)[1]

    def valid_mask(self) -> Mask:
        """(height, width) mask of the pixel centres that are images of rays."""
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return self.lift(np.stack([u, v], axis=-1))[1]

    # --- derivatives ------------------------------------------------------------------
    def projection_jacobian(self, X: Points3) -> FloatArray:
        """Jacobian dm/dX (..., N, 2, 3) of the normalized coordinates ``project_normalized(X)``.

        The feature sets' coordinates: their interaction matrices are this Jacobian
        times dX/dt = [-I, skew(X)] (v, omega) (``interaction_from_projection_jacobian``).
        """
        raise NotImplementedError

    def pixel_jacobian(self, X: Points3) -> FloatArray:
        """Jacobian duv/dX (..., N, 2, 3) of the pixels ``project(X)``: K[:2, :2] dm/dX."""
        return self.K[:2, :2] @ self.projection_jacobian(X)

    def point_interaction(self, m: Normalized, depth: FloatArray) -> FloatArray:
        """(..., 2N, 6) interaction matrix of the normalized image points ``m`` at ``depth``.

        ds/dt = L (v, omega) with s = (x_1, y_1, ...), camera-frame twist, static target;
        ``depth`` in the model's convention (``depth``). Models with a closed form
        (pinhole, unified) override this composition of ``projection_jacobian``.
        """
        X = self.ray_to_point(float_array("m", m, (-1, 2)), depth)
        return interaction_from_projection_jacobian(self.projection_jacobian(X), X)


@dataclass(frozen=True)
class PinholeCamera(_Intrinsics):
    """Perspective (pinhole) camera, optionally with a zoom lens.

    Args:
        f: focal length, pixels (> 0).
        u0, v0: principal point, pixels.
        width, height: image size, pixels.
        aspect: keyword only; ratio of the vertical to the horizontal focal length (Malis' r).
        skew: keyword only; skew factor s (K[0, 1] = s f).
        zoom: keyword only; optional ``ZoomLens``; ``with_focal`` and ``zoomed`` respect it.

    Depth convention: ``depth(X)`` is Z, the coordinate along the optical axis.
    """

    def _project_normalized(self, X: Points3) -> tuple[Normalized, Mask]:
        Z = X[..., 2:]
        valid = Z[..., 0] > 0
        if all_true(valid):  # the common case, without the masking
            return X[..., :2] / Z, valid
        safe = np.where(valid, Z[..., 0], 1.0)
        m = X[..., :2] / safe[..., None]
        m[~valid] = np.nan
        return m, valid

    def _lift_normalized(self, m: Normalized) -> tuple[Rays, Mask]:
        h = np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1)
        valid = np.all(np.isfinite(m), axis=-1)
        return h / np.linalg.norm(h, axis=-1, keepdims=True), valid

    def depth(self, X: Points3) -> FloatArray:  # noqa: D102
        return float_array("X", X, (-1, 3))[..., 2]

    def projection_jacobian(self, X: Points3) -> FloatArray:  # noqa: D102
        X = float_array("X", X, (-1, 3))
        iz = 1.0 / X[..., 2]
        zero = np.zeros_like(iz)
        rows = [[iz, zero, -X[..., 0] * iz * iz], [zero, iz, -X[..., 1] * iz * iz]]
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    def point_interaction(self, m: Normalized, depth: FloatArray) -> FloatArray:
        """Chaumette & Hutchinson 2006 eq. (11), ``perspective_point_interaction``."""
        return perspective_point_interaction(m, depth)

    def ray_to_point(self, m: Normalized, depth: FloatArray) -> Points3:  # noqa: D102
        depth = np.asarray(depth, dtype=float)
        return np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1) * depth[..., None]


@dataclass(frozen=True)
class UnifiedCamera(_Intrinsics):
    """Unified central projection model (Geyer-Daniilidis, Barreto, Mei), Tahri 2010 eq. (1)-(2).

    A point X is projected onto the unit sphere, then perspectively from a centre
    shifted by ``xi`` along -z: m = (X / (Z + xi |X|), Y / (Z + xi |X|), 1), p = K m.
    ``xi = 0`` is exactly the pinhole camera; ``xi = 1`` the parabolic mirror; fisheye
    lenses are well modelled with xi around 1 to 2.

    Domain: a point projects one-to-one where Z/|X| > -min(xi, 1/xi); for xi > 1 only the
    image disk of normalized radius 1/sqrt(xi^2 - 1) is made of rays, and points
    further back would fold onto it, so they are reported invalid. The widest field of
    view is 2 arccos(-min(xi, 1/xi)), above 180 degrees for any xi > 0.

    Args:
        f, u0, v0, width, height, aspect, skew, zoom: as for ``PinholeCamera``.
        xi: mirror / lens parameter, >= 0.

    Depth convention: ``depth(X)`` is the range |X| (Z can be negative beyond 180 deg).
    """

    xi: float

    parameter_names: ClassVar[tuple[str, ...]] = _Intrinsics.parameter_names + ("xi",)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "xi", finite_scalar("xi", self.xi, nonneg=True))

    @property
    def _max_angle(self) -> float:
        return math.acos(self._cos_limit)

    @property
    def _cos_limit(self) -> float:
        """Smallest Z/|X| of the one-to-one domain (exclusive)."""
        return -min(self.xi, 1.0 / self.xi) if self.xi > 0 else 0.0

    def _project_normalized(self, X: Points3) -> tuple[Normalized, Mask]:
        rho = np.linalg.norm(X, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            valid = (rho > 0) & (X[..., 2] > self._cos_limit * rho)
        denom = np.where(valid, X[..., 2] + self.xi * rho, 1.0)
        m = X[..., :2] / denom[..., None]
        m[~valid] = np.nan
        return m, valid

    def _lift_normalized(self, m: Normalized) -> tuple[Rays, Mask]:
        x, y = m[..., 0], m[..., 1]
        r2 = x * x + y * y
        disc = 1.0 + (1.0 - self.xi**2) * r2
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(r2) & (disc >= 0)
        lam = (self.xi + np.sqrt(np.where(valid, disc, 0.0))) / (1.0 + np.where(valid, r2, 0.0))
        rays = np.stack([lam * x, lam * y, lam - self.xi], axis=-1)
        rays[~valid] = np.nan
        return rays, valid

    def depth(self, X: Points3) -> FloatArray:  # noqa: D102
        return np.linalg.norm(float_array("X", X, (-1, 3)), axis=-1)

    def ray_to_point(self, m: Normalized, depth: FloatArray) -> Points3:  # noqa: D102
        return self._lift_normalized(m)[0] * np.asarray(depth, dtype=float)[..., None]

    def _jacobian_from_rays(self, m: Normalized, s: Rays, rho: FloatArray) -> FloatArray:
        """dm/dX = (1/D) ([I2, 0] - m (xi s_x, xi s_y, 1 + xi s_z)), D = rho (s_z + xi)."""
        xi = self.xi
        D = rho * (s[..., 2] + xi)
        g = np.stack([xi * s[..., 0], xi * s[..., 1], 1 + xi * s[..., 2]], axis=-1)
        return (np.eye(2, 3) - m[..., :, None] * g[..., None, :]) / D[..., None, None]

    def projection_jacobian(self, X: Points3) -> FloatArray:  # noqa: D102
        X = float_array("X", X, (-1, 3))
        rho = np.linalg.norm(X, axis=-1)
        m, _ = self.project_normalized(X)
        return self._jacobian_from_rays(m, X / rho[..., None], rho)

    def point_interaction(self, m: Normalized, depth: FloatArray) -> FloatArray:
        """Interaction matrices of unified-model image points (Barreto et al. 2002).

        With X = rho s (s the unit ray, rho = ``depth`` the range) and D = Z + xi rho,
        m = (X/D, Y/D) has dm/dX = (1/D) ([I2, 0] - m (xi s_x, xi s_y, 1 + xi s_z)) and
        L = dm/dX [-I, skew(X)]. For xi = 0 this is the pinhole's with Z = rho s_z.

        Raises:
            ValueError: points of ``m`` outside the model's image domain.
        """
        m = float_array("m", m, (-1, 2))
        s, valid = self._lift_normalized(m)
        if not np.all(valid):
            raise ValueError("m contains points outside the unified model's image domain")
        rho = np.asarray(depth, dtype=float)
        X = s * rho[..., None]
        return interaction_from_projection_jacobian(self._jacobian_from_rays(m, s, rho), X)


_DISTORTION = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class BrownConradyCamera(PinholeCamera):
    """Pinhole camera with Brown-Conrady radial-tangential lens distortion (OpenCV's model).

    The normalized coordinates m = (x, y) = (X/Z, Y/Z) are the undistorted ones, so
    every feature set sees a perspective camera; the lens moves them before K::

        r^2 = x^2 + y^2,  c = 1 + k1 r^2 + k2 r^4 + k3 r^6
        x_d = x c + 2 p1 x y + p2 (r^2 + 2 x^2)
        y_d = y c + p1 (r^2 + 2 y^2) + 2 p2 x y,   p = K (x_d, y_d, 1)

    ``normalize`` undoes K and the lens (Newton iterations on the distortion map); a
    pixel whose undistortion does not converge, or a point beyond the radius where the
    radial map folds back (d(r c)/dr <= 0, barrel distortion) or where the distortion
    map's Jacobian is not positive, is reported invalid. Zero distortion is the pinhole
    camera bit for bit.

    Args:
        f, u0, v0, width, height, aspect, skew, zoom: as for ``PinholeCamera``.
        k1, k2, k3: keyword only; radial coefficients.
        p1, p2: keyword only; tangential coefficients.
    """

    k1: float = dataclasses.field(default=0.0, kw_only=True)
    k2: float = dataclasses.field(default=0.0, kw_only=True)
    p1: float = dataclasses.field(default=0.0, kw_only=True)
    p2: float = dataclasses.field(default=0.0, kw_only=True)
    k3: float = dataclasses.field(default=0.0, kw_only=True)

    parameter_names: ClassVar[tuple[str, ...]] = _Intrinsics.parameter_names + _DISTORTION

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in _DISTORTION:
            object.__setattr__(self, name, finite_scalar(name, getattr(self, name)))

    @property
    def distorted(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return any(getattr(self, n) != 0.0 for n in _DISTORTION)

    @property
    def max_radius2(self) -> float:
        """Largest r^2 of the one-to-one domain: first root of d(r c)/dr (inf if none)."""
        # d(r c)/dr = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6, a cubic in r^2
        roots = np.roots([7 * self.k3, 5 * self.k2, 3 * self.k1, 1.0])
        real = roots[np.isreal(roots)].real if roots.size else roots
        positive = real[real > 0]
        return float(positive.min()) if positive.size else math.inf

    def distort(self, m: Normalized) -> Normalized:
        """The lens: undistorted normalized coordinates (..., N, 2) -> distorted ones."""
        m = float_array("m", m, (-1, 2), finite=False)
        if not self.distorted:
            return m
        x, y = m[..., 0], m[..., 1]
        r2 = x * x + y * y
        c = 1 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xy = x * y
        xd = x * c + 2 * self.p1 * xy + self.p2 * (r2 + 2 * x * x)
        yd = y * c + self.p1 * (r2 + 2 * y * y) + 2 * self.p2 * xy
        return np.stack([xd, yd], axis=-1)

    def distortion_jacobian(self, m: Normalized) -> FloatArray:
        """Jacobian of the lens, d distort(m) / dm (..., N, 2, 2)."""
        m = float_array("m", m, (-1, 2), finite=False)
        x, y = m[..., 0], m[..., 1]
        r2 = x * x + y * y
        c = 1 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        dc = self.k1 + r2 * (2 * self.k2 + 3 * self.k3 * r2)  # dc/d(r^2)
        p1, p2 = self.p1, self.p2
        dxx = c + 2 * x * x * dc + 2 * p1 * y + 6 * p2 * x
        dxy = 2 * x * y * dc + 2 * p1 * x + 2 * p2 * y
        dyx = 2 * x * y * dc + 2 * p1 * x + 2 * p2 * y
        dyy = c + 2 * y * y * dc + 6 * p1 * y + 2 * p2 * x
        return np.stack([np.stack([dxx, dxy], -1), np.stack([dyx, dyy], -1)], axis=-2)

    def _in_domain(self, m: Normalized) -> Mask:
        """Undistorted points inside the one-to-one region of the lens."""
        with np.errstate(invalid="ignore"):
            r2 = np.sum(m * m, axis=-1)
            inside = r2 < self.max_radius2
            return inside & (np.linalg.det(self.distortion_jacobian(m)) > 0)

    def undistort(self, md: Normalized, *, iterations: int = 30, tol: float = 1e-13):
        """Invert the lens by Newton's method: distorted (..., N, 2) -> (undistorted, valid).

        Invalid (NaN) where the iteration does not converge to a point of the domain.
        """
        md = float_array("md", md, (-1, 2), finite=False)
        if not self.distorted:
            return md, np.all(np.isfinite(md), axis=-1)
        m = md.copy()
        finite = np.all(np.isfinite(md), axis=-1)
        m[~finite] = 0.0
        for _ in range(iterations):
            r = self.distort(m) - np.where(finite[..., None], md, 0.0)
            J = self.distortion_jacobian(m)
            with np.errstate(invalid="ignore", divide="ignore"):
                step = np.linalg.solve(J, r[..., None])[..., 0]
            step = np.where(np.isfinite(step), step, 0.0)
            m = m - step
            if np.all(np.abs(step) <= tol * (1 + np.abs(m))):
                break
        residual = np.max(np.abs(self.distort(m) - np.where(finite[..., None], md, 0.0)), -1)
        valid = finite & (residual <= 1e-10 * (1 + np.max(np.abs(md), -1))) & self._in_domain(m)
        m[~valid] = np.nan
        return m, valid

    def to_pixels(self, m: Normalized) -> Pixels:
        """Map undistorted normalized coordinates to pixels: p = K distort(m)."""
        return super().to_pixels(m)

    def _to_pixels(self, m: Normalized) -> Pixels:
        return super()._to_pixels(self.distort(m))

    def normalize(self, uv: Pixels) -> Normalized:
        """Map pixels to undistorted normalized coordinates (NaN where not a ray)."""
        return self.undistort(super().normalize(uv))[0]

    def _project_normalized(self, X: Points3) -> tuple[Normalized, Mask]:
        m, valid = super()._project_normalized(X)
        if self.distorted:
            valid &= self._in_domain(m)
            m[~valid] = np.nan
        return m, valid

    def pixel_jacobian(self, X: Points3) -> FloatArray:
        """Jacobian duv/dX (..., N, 2, 3): K[:2, :2] d distort/dm dm/dX."""
        if not self.distorted:
            return super().pixel_jacobian(X)
        X = float_array("X", X, (-1, 3))
        m = X[..., :2] / X[..., 2:3]
        J = self.distortion_jacobian(m) @ self.projection_jacobian(X)
        return self.K[:2, :2] @ J


Camera = PinholeCamera | UnifiedCamera | BrownConradyCamera
"""Any camera model of the suite."""


# --- the registry ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CameraType:
    """A registered camera model and the suite's default camera of that model.

    Args:
        cls: the camera class.
        focal: default focal length, px.
        size: default square image size, px (principal point at its centre).
        params: the model's parameters beyond K, with their defaults (``xi``, ...).
        doc: one line for the CLI's help.
    """

    cls: Callable[..., Any]
    focal: float
    size: int
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    doc: str = ""


CAMERA_TYPES: dict[str, CameraType] = {
    "pinhole": CameraType(
        PinholeCamera, 800.0, 800, doc="Tahri 2010 sec. IV-C: F = 800 px, 800x800"
    ),
    "brown-conrady": CameraType(
        BrownConradyCamera,
        800.0,
        800,
        {"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0, "k3": 0.0},
        doc="the pinhole camera with radial-tangential distortion k1, k2, p1, p2, k3",
    ),
    "unified": CameraType(
        UnifiedCamera,
        500.0,
        600,
        {"xi": 1.71},
        doc="Tahri's omnidirectional camera: F = 500 px, 600x600, xi",
    ),
}
"""Camera models by the name the CLI and configurations use (``--camera`` choices)."""


def make_camera(
    name: str, *, focal: float | None = None, size: int | None = None, **params: float
) -> Camera:
    """The registered camera ``name`` (a key of ``CAMERA_TYPES``) with its defaults.

    Args:
        name: the camera model.
        focal: focal length, px (default the model's).
        size: square image size, px; the principal point is its centre.
        **params: the model's own parameters (e.g. ``xi``); others raise.

    Raises:
        ValueError: an unknown name or parameter.
    """
    kind = CAMERA_TYPES[choice("camera", name, tuple(CAMERA_TYPES))]
    unknown = sorted(set(params) - set(kind.params))
    if unknown:
        allowed = ", ".join(kind.params) or "none"
        raise ValueError(f"camera {name!r} has no parameter {unknown[0]!r}; allowed: {allowed}")
    size = kind.size if size is None else size
    f = kind.focal if focal is None else focal
    return kind.cls(f, size / 2, size / 2, size, size, **{**kind.params, **params})
