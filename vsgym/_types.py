"""Shape-named array aliases used in signatures and docstrings.

The names say the shape: a leading ``...`` means any batch dimensions
(for example one per simulated run).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

FloatArray: TypeAlias = NDArray[np.float64]
BoolArray: TypeAlias = NDArray[np.bool_]

Points3: TypeAlias = FloatArray
"""(..., N, 3) points in metres, in the frame the function names."""
Pixels: TypeAlias = FloatArray
"""(..., N, 2) image points (u, v) in pixels."""
Normalized: TypeAlias = FloatArray
"""(..., N, 2) normalized image coordinates (x, y) = first two entries of K^-1 p."""
Rays: TypeAlias = FloatArray
"""(..., N, 3) unit vectors on the projection sphere."""
Mask: TypeAlias = BoolArray
"""(..., N) per-point validity."""
Pose: TypeAlias = FloatArray
"""(..., 4, 4) homogeneous transform T_ab mapping frame-b coordinates into frame a."""
Twist: TypeAlias = FloatArray
"""(..., 6) velocity screw (v, omega), expressed in the current camera frame."""
Matrix3: TypeAlias = FloatArray
"""(3, 3) matrix."""
