"""Rigid-body geometry: poses, the exact SE(3) exponential of a twist, pose errors.

Poses are 4x4 homogeneous matrices ``T_ab`` (frame b expressed in frame a), batched
over leading dimensions. Rotations go through ``scipy.spatial.transform.Rotation``.
Twists are (v, omega): linear then angular velocity, expressed in the body (camera)
frame, so that a camera pose evolves as ``T_wc(t + dt) = T_wc(t) @ exp(dt * twist)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from vsgym._checks import float_array
from vsgym._types import FloatArray, Points3, Pose, Twist

__all__ = [
    "make_pose",
    "pose_from_rotvec",
    "rotation_matrix",
    "rotation_vector",
    "invert",
    "transform_points",
    "skew",
    "se3_exp",
    "integrate_twist",
    "pose_error",
    "adjoint",
    "rotation_from_matrix",
    "quaternion_from_matrix",
    "rotation_vector_from_quaternion",
    "relative_pose_error",
]


def skew(w: FloatArray) -> FloatArray:
    """Cross-product matrices (..., 3, 3) of vectors w (..., 3), so that W x = w x x."""
    w = np.asarray(w, dtype=float)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    W = np.zeros(w.shape + (3,))  # filled in place: a fifth of the cost of stacking rows
    W[..., 0, 1], W[..., 0, 2] = -wz, wy
    W[..., 1, 0], W[..., 1, 2] = wz, -wx
    W[..., 2, 0], W[..., 2, 1] = -wy, wx
    return W


def make_pose(R: FloatArray, t: FloatArray) -> Pose:
    """Homogeneous transforms from rotation matrices (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,):
        raise ValueError(f"make_pose needs R (..., 3, 3) and t (..., 3), got {R.shape}, {t.shape}")
    if R.ndim == 2 and t.ndim == 1:
        shape = ()  # one pose: np.broadcast_shapes costs more than the rest
    else:
        shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_from_rotvec(rotvec: FloatArray, t: FloatArray) -> Pose:
    """Pose from a rotation vector theta*u (radians) and a translation (metres)."""
    rotvec = float_array("rotvec", rotvec, (3,))
    flat = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix()
    return make_pose(flat.reshape(rotvec.shape[:-1] + (3, 3)), t)


def rotation_from_matrix(R: FloatArray) -> Rotation:
    """``Rotation.from_matrix(R)`` of one (3, 3) rotation matrix, its validity check made cheap.

    scipy checks the determinant and that R R^T is I to within 1e-12 (about three
    quarters of its 55 us), and orthonormalizes R where it is not. Where R R^T is
    within 1e-13 of I and det R > 0, that check passes, and R goes to scipy with
    ``assume_valid=True``: the same rotation, bit for bit. Any other R (a stack of
    matrices too) takes scipy's own path.
    """
    R = np.asarray(R, dtype=float)
    if _rotation_rows(R) is not None:
        return Rotation.from_matrix(R, assume_valid=True)
    return Rotation.from_matrix(R)


def quaternion_from_matrix(R: FloatArray) -> FloatArray:
    """The unit quaternion (x, y, z, w) of one (3, 3) rotation matrix.

    ``Rotation.from_matrix(R).as_quat()`` bit for bit (a test checks it), a tenth of its
    cost: Markley's method, with scipy's choice of the largest of the diagonal and the
    trace and its order of operations, on Python floats. Where R fails
    ``rotation_from_matrix``'s check, scipy's result.
    """
    R = np.asarray(R, dtype=float)
    m = _rotation_rows(R)
    if m is None:
        return rotation_from_matrix(R).as_quat()
    trace = m[0][0] + m[1][1] + m[2][2]
    i, top = 0, m[0][0]  # the first largest of m00, m11, m22, trace, as scipy's argmax
    for k in (1, 2):
        if m[k][k] > top:
            i, top = k, m[k][k]
    if trace > top:
        q = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1], 1 + trace]
    else:
        j, k = (i + 1) % 3, (i + 2) % 3
        q = [0.0, 0.0, 0.0, m[k][j] - m[j][k]]
        q[i] = 1 - trace + 2 * m[i][i]
        q[j] = m[j][i] + m[i][j]
        q[k] = m[k][i] + m[i][k]
    x, y, z, w = q
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    return np.array([x / norm, y / norm, z / norm, w / norm])


def rotation_vector_from_quaternion(q: FloatArray) -> FloatArray:
    """The rotation vector theta*u (3,) of a unit quaternion (x, y, z, w), theta in [0, pi].

    scipy's ``as_rotvec`` of the rotation that stores q, bit for bit: its sign choice,
    angle and small-angle series, on Python floats. So ``Rotation.from_matrix(R).as_rotvec()``
    is ``rotation_vector_from_quaternion(quaternion_from_matrix(R))`` (a test checks it).
    """
    x, y, z, w = np.asarray(q, dtype=float).tolist()
    if w < 0 or (w == 0 and (x < 0 or (x == 0 and (y < 0 or (y == 0 and z < 0))))):
        x, y, z, w = -x, -y, -z, -w  # the quaternion of w >= 0: theta in [0, pi]
    theta = 2 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    if theta <= 1e-3:
        t2 = theta * theta
        scale = 2 + t2 / 12 + 7 * t2 * t2 / 2880  # theta / sin(theta / 2), its series
    else:
        scale = theta / math.sin(theta / 2)
    return np.array([scale * x, scale * y, scale * z])


def _rotation_rows(R: np.ndarray) -> list | None:
    """The rows of R (lists) where R is a rotation matrix that scipy's check passes.

    That is one (3, 3) R with R R^T within 1e-13 of I and det R > 0 (a NaN or an inf
    entry fails one of the two), on Python floats; None for any other array.
    """
    if R.shape != (3, 3):
        return None
    rows = R.tolist()
    (a, b, c), (d, e, f), (g, h, i) = rows
    off = max(
        abs(a * a + b * b + c * c - 1.0),
        abs(d * d + e * e + f * f - 1.0),
        abs(g * g + h * h + i * i - 1.0),
        abs(a * d + b * e + c * f),
        abs(a * g + b * h + c * i),
        abs(d * g + e * h + f * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return rows if off <= 1e-13 and det > 0 else None


def rotation_matrix(rotvec: FloatArray) -> FloatArray:
    """The rotation matrix (3, 3) of one rotation vector theta*u (Rodrigues' formula).

    On Python floats, a sixth of ``pose_from_rotvec``'s cost; equal to scipy's to
    rounding (1e-16), not bit for bit.
    """
    x, y, z = np.asarray(rotvec, dtype=float).tolist()
    theta = math.sqrt(x * x + y * y + z * z)
    if theta == 0.0:
        return np.eye(3)
    half = 0.5 * theta
    a = math.sin(theta) / theta
    b = 2.0 * (math.sin(half) / theta) ** 2  # (1 - cos theta) / theta^2, exact at small theta
    xx, yy, zz, xy, xz, yz = b * x * x, b * y * y, b * z * z, b * x * y, b * x * z, b * y * z
    return np.array(
        [
            [1.0 - yy - zz, xy - a * z, xz + a * y],
            [xy + a * z, 1.0 - xx - zz, yz - a * x],
            [xz - a * y, yz + a * x, 1.0 - xx - yy],
        ]
    )


def rotation_vector(R: FloatArray) -> FloatArray:
    """The rotation vector theta*u (3,) of one (3, 3) rotation matrix, theta in [0, pi].

    atan2(sin, cos) of the angle on Python floats, a tenth of scipy's cost; near pi,
    where the axis is no longer the skew part's, scipy's ``as_rotvec`` (its bits, on floats).
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    a, b, c = r21 - r12, r02 - r20, r10 - r01  # 2 sin(theta) u
    cos = 0.5 * ((r00 + r11 + r22) - 1.0)
    if cos < -0.9:
        return rotation_vector_from_quaternion(quaternion_from_matrix(R))  # scipy's bits
    s2 = math.sqrt(a * a + b * b + c * c)  # 2 sin(theta)
    if s2 == 0.0:
        return np.zeros(3)
    k = math.atan2(0.5 * s2, cos) / s2
    return np.array([a * k, b * k, c * k])


def invert(T: Pose) -> Pose:
    """Inverse of homogeneous transforms: (R, t)^-1 = (R^T, -R^T t)."""
    T = np.asarray(T, dtype=float)
    out = np.zeros(T.shape)
    Rt = T[..., :3, :3].swapaxes(-1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_ab: Pose, X_b: Points3) -> Points3:
    """Express points given in frame b in frame a: X_a = R_ab X_b + t_ab.

    ``T_ab`` is (..., 4, 4) and ``X_b`` is (..., N, 3); batch dimensions broadcast.
    """
    T_ab = np.asarray(T_ab, dtype=float)
    X_b = np.asarray(X_b, dtype=float)
    return np.einsum("...ij,...nj->...ni", T_ab[..., :3, :3], X_b) + T_ab[..., None, :3, 3]


def se3_exp(twist: Twist) -> Pose:
    """Exact exponential of twists xi = (v, omega): the rigid motion of a constant screw.

    The rotation is ``Rotation.from_rotvec(omega)``; the translation is J(omega) v with
    the left Jacobian of SO(3), J = I + (1 - cos t)/t^2 W + (t - sin t)/t^3 W^2
    (t = |omega|, W = skew(omega)), evaluated by its Taylor series for small t.
    """
    twist = float_array("twist", twist, (6,))
    v, w = twist[..., :3], twist[..., 3:]
    flat_w = w.reshape(-1, 3)
    R = Rotation.from_rotvec(flat_w).as_matrix().reshape(w.shape[:-1] + (3, 3))
    theta2 = np.sum(w * w, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - theta2 / 120.0, (ts - np.sin(ts)) / ts**3)
    W = skew(w)
    J = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
    return make_pose(R, np.einsum("...ij,...j->...i", J, v))


def integrate_twist(T: Pose, twist: Twist, dt: float | FloatArray = 1.0) -> Pose:
    """Pose after applying the body-frame twist for ``dt``: T @ exp(dt * twist)."""
    dt = np.asarray(dt, dtype=float)
    return np.asarray(T, dtype=float) @ se3_exp(np.asarray(twist, dtype=float) * dt[..., None])


def pose_error(T: Pose, T_ref: Pose) -> tuple[FloatArray, FloatArray]:
    """Translation (metres) and rotation angle (radians) between poses of the same frame.

    Both poses are of the camera in one common frame; the error is that of the
    relative pose T_ref^-1 T: |t| and the angle of its rotation, in [0, pi].
    """
    return relative_pose_error(invert(T_ref) @ np.asarray(T, dtype=float))


def relative_pose_error(D: Pose) -> tuple[FloatArray, FloatArray]:
    """``pose_error`` of relative poses D = T_ref^-1 T (..., 4, 4): |t| and the angle of R."""
    D = np.asarray(D, dtype=float)
    if D.ndim == 2:
        # one pair of poses: the same sums on Python floats, a fifth of the numpy calls
        (r00, r01, r02, x), (r10, r11, r12, y), (r20, r21, r22, z), _ = D.tolist()
        a, b, c = r21 - r12, r02 - r20, r10 - r01
        sin = 0.5 * math.sqrt(a * a + b * b + c * c)
        cos = 0.5 * ((r00 + r11 + r22) - 1.0)
        return np.float64(math.sqrt(x * x + y * y + z * z)), np.arctan2(sin, cos)
    t = D[..., :3, 3]
    R = D[..., :3, :3]
    # atan2(sin, cos) of the rotation angle: accurate at every angle, 0 and pi included
    axis = (R - R.swapaxes(-1, -2))[..., _AXIS_ROWS, _AXIS_COLS]
    # |x| as np.linalg.norm(x, axis=-1) computes it, without its wrapper
    trans = np.sqrt(np.add.reduce(t * t, axis=-1))
    sin = 0.5 * np.sqrt(np.add.reduce(axis * axis, axis=-1))
    cos = 0.5 * (R.trace(axis1=-2, axis2=-1) - 1.0)
    return trans, np.arctan2(sin, cos)


# (R21 - R12, R02 - R20, R10 - R01): the axis of a rotation matrix times 2 sin(angle)
_AXIS_ROWS, _AXIS_COLS = [2, 0, 1], [1, 2, 0]


def adjoint(T: Pose) -> FloatArray:
    """(..., 6, 6) adjoint of T_ab: maps a twist (v, omega) in frame b to frame a."""
    T = np.asarray(T, dtype=float)
    R, t = T[..., :3, :3], T[..., :3, 3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., :3, 3:] = skew(t) @ R
    return A
