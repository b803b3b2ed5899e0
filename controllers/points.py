"""Image-point features and their interaction matrices.

The feature of a point is its normalized image coordinates m = (x, y) under the
controller's camera model: K^-1 p for a pinhole, the unified-model plane coordinates
(X / (Z + xi |X|), Y / (Z + xi |X|)) for a unified camera.

Sign convention (all interaction matrices of the suite): ds/dt = L @ (v, omega), with
(v, omega) the velocity of the camera expressed in the camera frame, for a static
target; a target point then moves in the camera frame as dX/dt = -v - omega x X.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsgym._checks import float_array
from vsgym._types import FloatArray, Normalized, Pixels
from vsgym.cameras import (
    Camera,
    UnifiedCamera,
    interaction_from_projection_jacobian,
    perspective_point_interaction,
)

__all__ = [
    "point_interaction",
    "unified_point_interaction",
    "interaction_from_projection_jacobian",
    "PointFeatures",
]


# the pinhole camera's closed form (Chaumette & Hutchinson 2006, eq. 11), one definition
point_interaction = perspective_point_interaction


def unified_point_interaction(m: Normalized, rho: FloatArray, xi: float) -> FloatArray:
    """Interaction matrices of image points of the unified model (Barreto et al. 2002).

    With X = rho s (s the unit ray, rho the range) and D = Z + xi rho, the point
    m = (X/D, Y/D) has dm/dX = (1/D) ([I2, 0] - m (xi s_x, xi s_y, 1 + xi s_z)), and
    L = dm/dX [-I, skew(X)]. For xi = 0 this is ``point_interaction`` with Z = rho s_z.
    The unified camera's ``point_interaction`` (``vsgym.cameras``).

    Args:
        m: (..., N, 2) unified-model normalized coordinates.
        rho: (..., N) ranges |X|, metres.
        xi: the model parameter.

    Returns:
        (..., 2N, 6), rows (x_1, y_1, ...), columns (v, omega) in the camera frame.
    """
    return UnifiedCamera(1.0, 0.0, 0.0, 1, 1, xi).point_interaction(m, rho)


@dataclass(frozen=True)
class PointFeatures:
    """Classic IBVS features: the normalized coordinates of every point, s = (x_1, y_1, ...).

    Args:
        camera: the controller's (nominal) camera model: it normalizes pixels and gives
            the interaction matrix of its normalized points (``camera.point_interaction``).
    """

    camera: Camera
    name: str = "points"

    def value(self, uv: Pixels) -> FloatArray:
        """(..., N, 2) pixels -> (..., 2N) features."""
        uv = float_array("uv", uv, (-1, 2))
        m = self.camera.normalize(uv)
        return m.reshape(m.shape[:-2] + (-1,))

    def interaction(self, uv: Pixels, depth: FloatArray) -> FloatArray:
        """(..., 2N, 6) interaction matrix at pixels ``uv`` with the model's depths.

        ``depth`` follows the camera's convention (``camera.depth``): Z for a pinhole,
        the range |X| for a unified camera.
        """
        return self.value_and_interaction(uv, depth)[1]

    def value_and_interaction(self, uv: Pixels, depth: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``value(uv)`` and ``interaction(uv, depth)``, normalizing the pixels once."""
        m = self.camera.normalize(float_array("uv", uv, (-1, 2)))
        depth = float_array("depth", depth, (-1,))
        if np.any(depth <= 0):
            raise ValueError("depth estimates must be > 0")
        return m.reshape(m.shape[:-2] + (-1,)), self.camera.point_interaction(m, depth)

    def error(self, s: FloatArray, s_star: FloatArray) -> FloatArray:
        """Feature error s - s* (plain difference for points)."""
        return s - s_star
