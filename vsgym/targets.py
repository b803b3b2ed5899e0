"""Target point sets of the reference papers, and seeded random sets.

A target's points are given in its own frame, as printed in the papers: about 1 m in
front of a camera at the identity pose, looking along +z. Each target also has a
default goal, ``desired_pose``, from which the suite's default cameras (800x800,
F = 800 px pinhole) see every point: the identity, except for ``tahri6`` whose 1.4 m
span needs the camera 0.8 m further back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsgym._checks import choice, finite_scalar, float_array, positive_int
from vsgym._types import Points3, Pose

__all__ = ["Target", "TARGET_NAMES", "get_target", "random_target"]


@dataclass(frozen=True)
class Target:
    """A named set of 3-D points (target frame, metres).

    Attributes:
        name: identifier.
        points: (N, 3) coordinates in the target frame.
        desired_pose: (4, 4) default goal: the camera pose in the target frame (T_tc).
        source: where the set comes from (paper and equation).
    """

    name: str
    points: Points3
    desired_pose: Pose = field(default_factory=lambda: np.eye(4))
    source: str = ""

    def __post_init__(self) -> None:
        pts = float_array("points", self.points, (-1, 3))
        if pts.ndim != 2 or len(pts) < 3:
            raise ValueError(f"a target needs an (N, 3) array with N >= 3 points, got {pts.shape}")
        pts = pts.copy()
        pts.flags.writeable = False
        pose = float_array("desired_pose", self.desired_pose, (4, 4)).copy()
        pose.flags.writeable = False
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "desired_pose", pose)

    @property
    def n_points(self) -> int:
        """Number of points."""
        return len(self.points)

    @property
    def coplanar(self) -> bool:
        """Whether all points lie on one plane (to 1e-9 of the target's size)."""
        centred = self.points - self.points.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        return bool(sv[-1] <= 1e-9 * max(sv[0], 1e-300))


_PAPER_SETS: dict[str, tuple[list[list[float]], str, float]] = {
    # Tahri et al. 2010, eq. (40): the square, 0.8 m wide, 1 m in front.
    "square": (
        [[-0.4, -0.4, 1.0], [0.4, -0.4, 1.0], [-0.4, 0.4, 1.0], [0.4, 0.4, 1.0]],
        "Tahri et al. 2010, eq. (40)",
        0.0,
    ),
    # Tahri et al. 2010, eq. (41): six points "generated randomly", non-coplanar.
    "tahri6": (
        [
            [-0.31, 0.07, 0.96],
            [0.68, -0.09, 1.04],
            [-0.00, -0.41, 0.99],
            [-0.69, 0.40, 1.01],
            [0.42, -0.28, 0.99],
            [-0.09, 0.32, 0.95],
        ],
        "Tahri et al. 2010, eq. (41)",
        -0.8,
    ),
    # Tahri et al. 2010, eq. (39): four non-coplanar points at the desired pose.
    "tahri4": (
        [[0.0, 0.2, 0.9], [-0.2, 0.0, 1.0], [0.0, -0.2, 1.0], [0.2, 0.0, 1.2]],
        "Tahri et al. 2010, eq. (39)",
        0.0,
    ),
    # Malis 2003, section 7: 7 non-coplanar points seen at f* = 2500 px on a PAL
    # (768x576) image. The paper gives no coordinates; this object of 12 cm x 10 cm
    # with 5 cm of relief fills about 40 % of that image at 1 m.
    "malis7": (
        [
            [-0.06, -0.05, 1.00],
            [0.06, -0.05, 1.00],
            [0.06, 0.05, 1.00],
            [-0.06, 0.05, 1.00],
            [0.00, -0.02, 0.95],
            [-0.03, 0.03, 0.97],
            [0.035, 0.015, 0.96],
        ],
        "Malis 2003, section 7 (coordinates chosen at the scale of the experiment)",
        0.0,
    ),
}

TARGET_NAMES: tuple[str, ...] = tuple(_PAPER_SETS)


def get_target(name: str) -> Target:
    """The named point set of the papers: one of ``TARGET_NAMES``."""
    choice("target", name, TARGET_NAMES)
    pts, source, back = _PAPER_SETS[name]
    goal = np.eye(4)
    goal[2, 3] = back
    return Target(name=name, points=np.array(pts), desired_pose=goal, source=source)


def random_target(
    rng: np.random.Generator,
    n_points: int = 6,
    *,
    coplanar: bool = False,
    depth: float = 1.0,
    half_width: float = 0.7,
    relief: float = 0.05,
) -> Target:
    """A random point set like Tahri eq. (41): x, y uniform in +-half_width at ``depth``.

    Args:
        rng: the random generator (the only source of randomness).
        n_points: number of points, >= 3.
        coplanar: all points at Z = depth, else Z uniform in depth +- relief.
        depth: distance of the set from the desired camera, metres.
        half_width: half the lateral extent, metres.
        relief: half the depth extent of a non-coplanar set, metres.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = positive_int("n_points", n_points)
    if n < 3:
        raise ValueError(f"n_points must be >= 3, got {n}")
    depth = finite_scalar("depth", depth, positive=True)
    half_width = finite_scalar("half_width", half_width, positive=True)
    relief = finite_scalar("relief", relief, nonneg=True)
    xy = rng.uniform(-half_width, half_width, size=(n, 2))
    z = np.full(n, depth) if coplanar else depth + rng.uniform(-relief, relief, size=n)
    return Target(name=f"random{n}", points=np.column_stack([xy, z]), source="random_target")
