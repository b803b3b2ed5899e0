"""Decoupled features on the unit sphere (Tahri, Mezouar, Chaumette, Corke, T-RO 2010).

Image points are lifted onto the unit sphere with the controller's camera model (any
camera of the unified model, the pinhole included). Translation is controlled by
rotation invariants of triangles of points, s_delta = 1/sqrt(Delta) (eq. 7, 33) or
I_t = 1/sqrt(I_1) (eq. 5, 31), which scale like depth; rotation by the sphere centroid
(x_sg, y_sg) and the mean orientation of the segments between points (eq. 34-35).

Every interaction matrix is assembled by the chain rule from the spherical point's
interaction matrix (eq. 9), L_Xs = [-(I - Xs Xs^T)/r, [Xs]_x], with r the point's
range: L_f = sum_h df/dXs_h L_Xs_h. This is the same quantity as the paper's closed
forms (eq. 10-21, 35) and holds for coplanar and non-coplanar sets alike; the tests
check it against finite differences and against eq. (35).

Sign convention as everywhere in the suite: ds/dt = L (v, omega), camera velocity in
the camera frame, static target.

A note on eq. (5): as printed, I_1 = m200 m020 - m200 m002 + m110^2 + m101^2 - m020 m002
+ m011^2 is not invariant to rotations (a sign was lost in the extraction); the
rotation invariant that also gives the paper's approximation (31) is the sum of the
principal 2x2 minors of the moment matrix M = sum_h Xs_h Xs_h^T,
I_1 = m200 m020 + m200 m002 + m020 m002 - m110^2 - m101^2 - m011^2 >= 0, used here.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vsgym._checks import choice, float_array
from vsgym._types import FloatArray, Pixels, Points3, Rays
from vsgym.cameras import Camera
from vsgym.geometry import invert, skew, transform_points
from vsgym.targets import Target

__all__ = [
    "sphere_point_interaction",
    "triangle_area",
    "invariant_i1",
    "select_triangles",
    "SphereFeatures",
    "wrap_angle",
]

TranslationFeature = Literal["sdelta", "it"]
TRANSLATION_FEATURES: tuple[str, ...] = ("sdelta", "it")


def wrap_angle(a: FloatArray) -> FloatArray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def sphere_point_interaction(s: Rays, r: FloatArray) -> FloatArray:
    """Interaction matrices of points on the unit sphere, Tahri 2010 eq. (9).

    L_Xs = [-(1/r) (I3 - Xs Xs^T), [Xs]_x]

    Args:
        s: (..., N, 3) unit vectors Xs.
        r: (..., N) ranges of the 3-D points (distance to the sphere centre), metres.

    Returns:
        (..., N, 3, 6): d Xs/dt = L (v, omega), camera velocity in the camera frame.
    """
    s = np.asarray(s, dtype=float)
    r = np.asarray(r, dtype=float)
    P = np.eye(3) - s[..., :, None] * s[..., None, :]
    return np.concatenate([-P / r[..., None, None], skew(s)], axis=-1)


# The hot kernels keep points coordinate-major, (3, N, B): coordinate, point, run. Each
# operation then runs over the B runs contiguously, where the (B, N, 3) layout had numpy
# loop over axes of length 3 (a sum over such an axis costs several times three slices).


def _coordinate_major(s: Rays) -> tuple[FloatArray, tuple[int, ...]]:
    """(..., N, 3) points -> a contiguous (3, N, B) copy, and the batch shape (...)."""
    return np.ascontiguousarray(s.reshape(-1, *s.shape[-2:]).transpose(2, 1, 0)), s.shape[:-2]


def _cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross products of coordinate-major vectors (3, ...) of one shape, as ``np.cross``."""
    out = np.empty(a.shape)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def _area3(P: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``triangle_area`` of vertices P (3, 3, T, B): coordinate, vertex, triangle, run."""
    a, b = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    h = _cross3(a, b)
    norm = np.sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2])
    n = h / np.where(norm > 0, norm, 1.0)  # a degenerate triangle has no normal
    # dDelta/dX2 = (X31 x n)/2, dDelta/dX3 = (n x X21)/2, dDelta/dX1 = -(sum)
    grad = np.empty(P.shape)
    grad[:, 1] = _cross3(b, n)
    grad[:, 2] = _cross3(n, a)
    grad[:, 1:] *= 0.5
    grad[:, 0] = -(grad[:, 1] + grad[:, 2])
    return 0.5 * norm, grad


def _orientation3(sc: FloatArray, seg: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Segment orientations (M, B) of points sc (3, N, B) and d theta / d Xs (3, 2, M, B).

    The gradient's axes: coordinate, end point (start, end), segment, run.
    """
    z = np.where(sc[2] > 0, sc[2], np.nan)  # behind the perspective plane
    mx, my = sc[0] / z, sc[1] / z
    ends = seg.T  # (2, M)
    xe, ye, ze = mx[ends], my[ends], z[ends]  # (2, M, B)
    dx, dy = xe[1] - xe[0], ye[1] - ye[0]
    theta = np.arctan2(dy, dx)
    d2 = dx * dx + dy * dy
    d2 = np.where(d2 > 0, d2, np.nan)  # coincident points: no orientation
    # d theta = (dx d(dy) - dy d(dx)) / d^2 = w . dm, and dm/ds = [[1/z, 0, -x/z],
    # [0, 1/z, -y/z]]: w^T dm/ds = (w_x, w_y, -w.m) / z, negated at the start point
    wx, wy = -dy / d2, dx / d2
    ze = ze * _END_SIGN[:, None, None]
    grad = np.empty((3,) + ze.shape)
    grad[0] = wx / ze
    grad[1] = wy / ze
    grad[2] = -(xe * wx + ye * wy) / ze
    return theta, grad


def _chain_rows3(g: FloatArray, s: FloatArray, r: FloatArray) -> FloatArray:
    """Rows g^T L_Xs of eq. (9) (6, K, B), gradients g and points s (3, K, B), ranges r (K, B).

    g^T [-(I - s s^T)/r, [s]_x] = [((g.s) s - g)/r, g x s]: the chain rule of every sphere
    feature, without forming the 3 x 6 matrices.
    """
    out = np.empty((6,) + r.shape)
    gs = g[0] * s[0] + g[1] * s[1] + g[2] * s[2]
    np.subtract(gs * s, g, out=out[:3])
    out[:3] /= r
    out[3:] = _cross3(g, s)
    return out


def _inverse_sqrt(q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """q^-1/2 and its derivative -q^-3/2 / 2; a degenerate q <= 0 gives NaN (that view only)."""
    q = np.where(q > 0, q, np.nan)
    return q**-0.5, -0.5 * q**-1.5


def triangle_area(s: Rays, tri: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Area Delta of the triangles of sphere points (eq. 7) and its gradient.

    Args:
        s: (..., N, 3) points on the sphere.
        tri: (T, 3) vertex indices.

    Returns:
        delta: (..., T) areas.
        grad: (..., T, 3, 3) d Delta / d Xs of the three vertices (vertex, coordinate).
    """
    sc, batch = _coordinate_major(np.asarray(s, dtype=float))
    tri = np.asarray(tri)
    delta, grad = _area3(sc[:, tri.T])
    T = len(tri)
    return delta.T.reshape(batch + (T,)), grad.transpose(3, 2, 1, 0).reshape(batch + (T, 3, 3))


def invariant_i1(s: Rays, subsets: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Rotation invariant I_1 (eq. 5, sign-corrected) of subsets of sphere points, and gradient.

    I_1 = (tr(M)^2 - tr(M^2)) / 2 with M = sum_h Xs_h Xs_h^T over the subset: the sum of
    the principal 2x2 minors of M, m200 m020 + m200 m002 + m020 m002 - m110^2 - m101^2 -
    m011^2; dI_1/dXs_h = 2 Xs_h^T (tr(M) I - M).

    Args:
        s: (..., N, 3) points on the sphere.
        subsets: (T, k) point indices of each subset (k >= 3).

    Returns:
        i1: (..., T); grad: (..., T, k, 3).
    """
    p = s[..., subsets, :]  # (..., T, k, 3)
    M = np.einsum("...ki,...kj->...ij", p, p)
    tr = np.trace(M, axis1=-2, axis2=-1)
    i1 = 0.5 * (tr**2 - np.sum(M * M, axis=(-2, -1)))
    A = tr[..., None, None] * np.eye(3) - M
    return i1, 2.0 * np.einsum("...ki,...ij->...kj", p, A)


def _translation_invariants(
    s: Rays, tri: np.ndarray, translation: str
) -> tuple[FloatArray, FloatArray]:
    """s_delta or I_t of the triangles (..., T) and their gradients (..., T, 3, 3)."""
    q, grad = triangle_area(s, tri) if translation == "sdelta" else invariant_i1(s, tri)
    f, df = _inverse_sqrt(q)
    return f, df[..., None, None] * grad


def select_triangles(
    X_ref: Points3, n: int = 4, translation: str = "sdelta"
) -> tuple[tuple[int, int, int], ...]:
    """The paper's choice of ``n`` triangles among a point set (Tahri 2010, section IV-C).

    The paper picks triangles whose centroids are not collinear and lie far apart "to
    allow a good conditioning of the interaction matrix"; this takes that aim directly:
    among the sets of ``n`` triangles whose centroids are not collinear, the one whose
    translational interaction matrix (n x 3) at the reference view has the largest
    ratio of smallest to largest singular value. The choice is invariant to camera
    rotations (they only rotate that matrix, eq. 28) and made once, so every run of a
    study uses the same features.

    Args:
        X_ref: (N, 3) camera-frame points at a reference view, N >= 4.
        n: number of triangles.
        translation: the invariant, "sdelta" or "it".
    """
    X = float_array("X_ref", X_ref, (-1, 3))
    if X.ndim != 2 or len(X) < 4:
        raise ValueError(f"select_triangles needs (N, 3) points with N >= 4, got {X.shape}")
    choice("translation", translation, TRANSLATION_FEATURES)
    return _select_triangles(np.ascontiguousarray(X).tobytes(), int(n), translation)


_COMBINATIONS_PER_BATCH = 1 << 15
"""Triangle sets scored per batch of ``_select_triangles`` (bounds its memory for large N)."""


@functools.lru_cache(maxsize=64)
def _select_triangles(X_bytes: bytes, n: int, translation: str) -> tuple[tuple[int, ...], ...]:
    """``select_triangles`` of the points in ``X_bytes``, scored in batches of sets.

    Cached: an env's base controller is rebuilt every episode on the same nominal target,
    and 7 points have 52360 sets of 4 among their 35 triangles (3 s one by one). The first
    set of the highest ratio wins, in ``itertools.combinations`` order, as one by one.
    """
    X = np.frombuffer(X_bytes).reshape(-1, 3)
    r = np.linalg.norm(X, axis=1)
    s = X / r[:, None]
    tri = np.array(list(itertools.combinations(range(len(X)), 3)))
    f, grad = _translation_invariants(s, tri, translation)
    Lv = np.einsum("tkc,tkcj->tj", grad, sphere_point_interaction(s, r)[tri])[:, :3]
    centroids = s[tri].mean(axis=1)
    finite = np.isfinite(f)
    Lv[~finite] = 0.0  # never chosen; keeps the SVDs of a batch finite
    combos = itertools.combinations(range(len(tri)), n)
    best, best_ratio = None, -1.0
    while True:
        chunk = itertools.islice(combos, _COMBINATIONS_PER_BATCH)
        idx = np.fromiter(itertools.chain.from_iterable(chunk), dtype=np.intp).reshape(-1, n)
        if not len(idx):
            break
        c = centroids[idx]
        sv_c = np.linalg.svd(c - c.mean(axis=1, keepdims=True), compute_uv=False)
        sv = np.linalg.svd(Lv[idx], compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = sv[:, -1] / sv[:, 0]
        valid = finite[idx].all(axis=1) & ~(sv_c[:, 1] <= 1e-2 * sv_c[:, 0])  # not collinear
        ratio = np.where(valid & ~np.isnan(ratio), ratio, -np.inf)
        k = int(np.argmax(ratio))
        if ratio[k] > best_ratio:
            best, best_ratio = idx[k], ratio[k]
    if best is None:
        raise ValueError("no set of non-degenerate triangles with non-collinear centroids")
    return tuple(tuple(int(v) for v in tri[i]) for i in best)


@functools.lru_cache(maxsize=16)
def _term_points(triangles: tuple[tuple[int, int, int], ...], n: int) -> np.ndarray:
    """The point of each chain-rule term of ``value_and_interaction``, in its order.

    Triangle vertices (vertex-major), segment ends (start points, then ends), centroid
    (x of every point, then y).
    """
    ends = _segments(n).T.ravel()
    idx = np.concatenate([np.asarray(triangles).T.ravel(), ends, np.tile(np.arange(n), 2)])
    idx.flags.writeable = False
    return idx


@functools.lru_cache(maxsize=16)
def _centroid_gradients(n: int) -> np.ndarray:
    """(3, 2n, 1) d x_sg / d Xs_h = e_x (n terms), then d y_sg / d Xs_h = e_y."""
    g = np.zeros((3, 2, n, 1))
    g[0, 0] = g[1, 1] = 1.0
    g = g.reshape(3, 2 * n, 1)
    g.flags.writeable = False
    return g


_END_SIGN = np.array([-1.0, 1.0])
"""Sign of d theta / d X at a segment's start and end point."""


@functools.lru_cache(maxsize=16)
def _segments(n: int) -> np.ndarray:
    """(M, 2) index pairs i < j of all segments between n points (cached: hot in studies)."""
    pairs = np.array(list(itertools.combinations(range(n), 2)))
    pairs.flags.writeable = False
    return pairs


@dataclass(frozen=True)
class SphereFeatures:
    """The decoupled feature vector of Tahri 2010: translation invariants, centroid, orientation.

    s = (f_1 .. f_T, x_sg, y_sg, theta) where f_t is s_delta = 1/sqrt(Delta) or
    I_t = 1/sqrt(I_1) of triangle t, (x_sg, y_sg) the first two coordinates of the
    sphere centroid and theta the mean orientation of the segments between all pairs
    of points on the perspective plane (eq. 34). The error of theta is the mean of the
    per-segment orientation errors, each wrapped to [-pi, pi), so that a segment
    turning past +-pi never makes the error jump.

    ``value`` returns the raw vector (f, x_sg, y_sg, theta_1 .. theta_M) with every
    segment's orientation; ``error`` and ``interaction`` have T + 3 rows.

    A view in which a triangle is degenerate, or a point lies behind the perspective
    plane of the orientation feature (z_s <= 0), gets NaN features: in a batch only
    that run is affected, and ``run_servo`` ends it as diverged (singularity).

    Args:
        camera: the controller's (nominal) camera model, used to lift pixels.
        triangles: the point triples of the translation features.
        translation: "sdelta" or "it".
        name: the feature set's name.
    """

    camera: Camera
    triangles: tuple[tuple[int, int, int], ...]
    translation: TranslationFeature = "sdelta"
    name: str = "sdelta"
    _tri: np.ndarray = field(init=False, repr=False, compare=False)
    _tri_key: tuple = field(init=False, repr=False, compare=False)  # hashable, for caches

    def __post_init__(self) -> None:
        choice("translation", self.translation, TRANSLATION_FEATURES)
        tri = np.asarray(self.triangles, dtype=int)
        if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) < 3:
            raise ValueError(f"triangles must be >= 3 index triples, got {self.triangles!r}")
        if np.any(tri < 0):
            raise ValueError(f"triangle indices must be >= 0, got {self.triangles!r}")
        repeated = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
        if repeated.any():  # a triangle of two points has no area: its feature is infinite
            raise ValueError(f"triangle {tuple(tri[repeated][0].tolist())} repeats a point")
        object.__setattr__(self, "_tri", tri)
        object.__setattr__(self, "_tri_key", tuple(map(tuple, tri.tolist())))

    @functools.cached_property
    def n_points(self) -> int:
        """Number of points the feature set expects (largest index + 1)."""
        return int(self._tri.max()) + 1  # cached: every lift checks it

    def _lift(self, uv: Pixels) -> tuple[FloatArray, Rays]:
        """Normalized coordinates and rays of the pixels (``camera.lift``, normalizing once)."""
        uv = float_array("uv", uv, (-1, 2))
        if uv.shape[-2] < self.n_points:
            raise ValueError(f"uv has {uv.shape[-2]} points, the triangles need {self.n_points}")
        m = self.camera.normalize(uv)
        s, valid = self.camera._lift_normalized(m)
        if not valid.all():
            raise ValueError("uv contains pixels that are not rays of the camera model")
        return m, s

    def _translation(self, s: Rays) -> tuple[FloatArray, FloatArray]:
        return _translation_invariants(s, self._tri, self.translation)

    def _translation3(self, s: Rays, sc: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Invariants (T, B) and gradients (3, 3, T, B) (coordinate, vertex), coordinate-major."""
        if self.translation == "sdelta":
            q, grad = _area3(sc[:, self._tri.T])
        else:
            i1, g = invariant_i1(s.reshape(-1, *s.shape[-2:]), self._tri)
            q, grad = i1.T, g.transpose(3, 2, 1, 0)
        f, df = _inverse_sqrt(q)
        return f, df * grad

    @staticmethod
    def _orientation(s: Rays, seg: np.ndarray) -> tuple[FloatArray, FloatArray]:
        """Segment orientations (..., M) on the perspective plane (eq. 34) and d theta/d Xs.

        Returns the gradients as (..., M, 2, 3): with respect to both end points.
        """
        sc, batch = _coordinate_major(s)
        theta, grad = _orientation3(sc, seg)
        M = len(seg)
        return theta.T.reshape(batch + (M,)), grad.transpose(3, 2, 1, 0).reshape(batch + (M, 2, 3))

    def _value3(self, s: Rays) -> tuple:
        """Coordinate-major rays, features (T + 2 + M, B), and the gradients of f and theta."""
        sc, batch = _coordinate_major(s)
        f, g_tr = self._translation3(s, sc)
        theta, g_th = _orientation3(sc, _segments(s.shape[-2]))
        centroid = sc[:2].sum(axis=1) / s.shape[-2]  # np.mean's sum and division
        value = np.concatenate([f, centroid, theta]).T.reshape(batch + (-1,))
        return sc, batch, value, g_tr, g_th

    def value(self, uv: Pixels) -> FloatArray:
        """Raw features (..., T + 2 + M): translation invariants, centroid, segment angles."""
        return self._value3(self._lift(uv)[1])[2]

    def error(self, s: FloatArray, s_star: FloatArray) -> FloatArray:
        """(..., T + 3) error: invariants and centroid differences, mean wrapped angle error."""
        k = len(self._tri) + 2
        angle = np.mean(wrap_angle(s[..., k:] - s_star[..., k:]), axis=-1, keepdims=True)
        return np.concatenate([s[..., :k] - s_star[..., :k], angle], axis=-1)

    def interaction(self, uv: Pixels, depth: FloatArray) -> FloatArray:
        """(..., T + 3, 6) interaction matrix, with depths in the camera's convention."""
        return self.value_and_interaction(uv, depth)[1]

    def value_and_interaction(self, uv: Pixels, depth: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``value(uv)`` and ``interaction(uv, depth)`` from one lift of the pixels.

        Each row is sum_h df/dXs_h L_Xs_h (eq. 9) over the points h the feature depends
        on, every (feature, point) term made at once by ``_chain_rows``.
        """
        depth = float_array("depth", depth, (-1,))
        if np.any(depth <= 0):
            raise ValueError("depth estimates must be > 0")
        m, s = self._lift(uv)
        N = s.shape[-2]
        r = np.linalg.norm(self.camera.ray_to_point(m, depth), axis=-1).reshape(-1, N).T
        sc, batch, value, g_tr, g_th = self._value3(s)
        T, M, B = len(self._tri), len(_segments(N)), sc.shape[-1]
        K_tr, K_th = 3 * T, 2 * M  # chain-rule terms: 3 per triangle, 2 per segment
        g = np.empty((3, K_tr + K_th + 2 * N, B))
        g[:, :K_tr] = g_tr.reshape(3, K_tr, B)
        g[:, K_tr : K_tr + K_th] = g_th.reshape(3, K_th, B)
        g[:, K_tr + K_th :] = _centroid_gradients(N)
        idx = _term_points(self._tri_key, N)
        rows = _chain_rows3(g, sc[:, idx], r[idx])  # (6, K, B)
        L = np.empty((B, T + 3, 6))
        L[:, :T] = rows[:, :K_tr].reshape(6, 3, T, B).sum(axis=1).T
        L[:, T : T + 2] = (rows[:, K_tr + K_th :].reshape(6, 2, N, B).sum(axis=2) / N).T
        L[:, T + 2] = rows[:, K_tr : K_tr + K_th].sum(axis=1).T / M
        return value, L.reshape(batch + (T + 3, 6))


def make_sphere_features(
    camera: Camera,
    target: Target,
    translation: TranslationFeature = "sdelta",
    triangles: Literal["selected", "all"] = "selected",
) -> SphereFeatures:
    """Sphere features of the paper for a target.

    Args:
        camera: the controller's (nominal) camera model.
        target: the point set (N >= 4); the selection uses its view from its
            ``desired_pose``.
        translation: "sdelta" (1/sqrt(Delta)) or "it" (1/sqrt(I_1)).
        triangles: "selected" (the paper's 4 triangles; all of them for 4 points) or
            "all" (every triple of points).
    """
    choice("triangles", triangles, ("selected", "all"))
    n = target.n_points
    if n < 4:
        raise ValueError(f"sphere features need >= 4 points, target {target.name!r} has {n}")
    if triangles == "all" or n == 4:
        tris = tuple(itertools.combinations(range(n), 3))
    else:
        X_ref = transform_points(invert(target.desired_pose), target.points)
        tris = select_triangles(X_ref, 4, translation)
    name = translation + ("-all" if triangles == "all" and n > 4 else "")
    return SphereFeatures(camera, tris, translation, name)
