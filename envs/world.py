"""The PyBullet world: one client, bodies by name, the eye-in-hand arm and the target.

``World`` is the only owner of a PyBullet client in the suite; every other piece takes
its ``client_id``. Bodies are created once (the arm when the world opens, the target
when it is first set) and moved on reset, never re-loaded; a target of another size (a
task that draws one per episode) is built once and parked out of view while unused.

A world whose images are rare (``lazy_target``: an env that renders nothing unless a user
asks, true or raster features) keeps the target's body where it was until the next image
(``sync_target``): the features project ``target`` at ``target_pose``, never the body, and
the body, a fixed multibody, costs each physics substep 40 % of the arm's own dynamics.
"""

from __future__ import annotations

import os
import warnings
import weakref

import numpy as np
import pybullet as p
import pybullet_data
from scipy.spatial.transform import Rotation

from vsgym._types import Pose
from vsgym.envs.detect import PALETTE_RGBA
from vsgym.envs.egl import forget_egl
from vsgym.targets import Target

__all__ = ["World"]


def _pose_to_pybullet(T: Pose) -> tuple[list[float], list[float]]:
    return list(T[:3, 3]), list(Rotation.from_matrix(T[:3, :3]).as_quat())


_PARKING = [0.0, 0.0, 1.0e4]
"""Where targets not in use wait: 10 km above the scene, beyond every far plane."""
_DISC_SEGMENTS = 96
DISC_THICKNESS = 1e-3
"""Thickness of the target's discs, metres (their visible face is half of it nearer)."""


def _disc_mesh(radius: float, thickness: float) -> tuple[list, list]:
    """A disc of ``radius`` as a 96-gon of the same area, both faces ``thickness`` apart.

    PyBullet's own cylinders are low-polygon and, for small radii, drawn visibly larger
    than asked (about 1.3x the radius at 3 mm): detection and its fast rasterized twin
    (``vsgym.envs.raster``) need the disc the target claims. No rim: at 1 mm it is never
    seen, and TinyRenderer pays for every triangle of every cube face of the fisheye.
    """
    k = _DISC_SEGMENTS
    # circumradius of the k-gon with the circle's area
    rc = radius * np.sqrt(2 * np.pi / (k * np.sin(2 * np.pi / k)))
    a = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    ring = np.stack([rc * np.cos(a), rc * np.sin(a)], axis=1)
    verts = []
    for z in (-thickness / 2, thickness / 2):
        verts += [[0.0, 0.0, z]] + [[x, y, z] for x, y in ring]
    idx = []
    for face, flip in ((0, True), (k + 1, False)):
        for j in range(k):
            tri = [face, face + 1 + j, face + 1 + (j + 1) % k]
            idx += tri[::-1] if flip else tri
    return verts, idx


def _disconnect(client_id: int) -> None:
    """Disconnect a client if it is still connected (the finalizer of a dropped world)."""
    forget_egl(client_id)  # PyBullet reuses client ids
    try:
        p.disconnect(physicsClientId=client_id)
    except p.error:  # already disconnected
        pass


class World:
    """A PyBullet client with named bodies, and the target the cameras see.

    A world dropped without ``close()`` disconnects its client when it is garbage
    collected (``weakref.finalize``), so that forgotten envs do not keep their clients.

    Args:
        gui: open the GUI (``render_mode="human"``) instead of the DIRECT client.
        timestep: physics step, seconds.
        lazy_target: build and move the target's body only when an image needs it
            (``sync_target``), not at every ``set_target`` and ``move_target``.

    Attributes:
        target: the target last set (``set_target``), or None.
        target_pose: its pose T_wt in the world (moved by ``move_target``).
        disc_radius: the radius of its discs, metres.
    """

    def __init__(
        self, *, gui: bool = False, timestep: float = 1.0 / 240.0, lazy_target: bool = False
    ) -> None:
        if gui and not os.environ.get("DISPLAY"):
            # PyBullet's GUI would hang waiting for an X server
            warnings.warn(
                "no display (DISPLAY unset): the GUI is replaced by a DIRECT client", stacklevel=2
            )
            gui = False
        self.client_id: int = p.connect(p.GUI if gui else p.DIRECT)
        self.timestep = timestep
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client_id)
        p.setTimeStep(timestep, physicsClientId=self.client_id)
        # A velocity-controlled arm: its low-level controller compensates gravity, so the
        # world has none; with no contacts either, 10 solver iterations track the joint
        # velocities as well as the default 50 (measured) at 60 % of the cost.
        p.setGravity(0, 0, 0, physicsClientId=self.client_id)
        p.setPhysicsEngineParameter(numSolverIterations=10, physicsClientId=self.client_id)
        self._finalizer = weakref.finalize(self, _disconnect, self.client_id)
        self.bodies: dict[str, int] = {}
        self._target_key: tuple | None = None
        # target bodies built earlier, out of view: key -> (body, link colours)
        self._parked: dict[tuple, tuple[int, list]] = {}
        self.target: Target | None = None
        self.target_pose: Pose = np.eye(4)
        self.disc_radius = 0.0
        self.lazy_target = lazy_target
        self._wanted_key: tuple | None = None  # (name, points, radius, board) of ``target``
        self._target_due = False  # whether the body lags target / target_pose

    # --- bodies -----------------------------------------------------------------------
    def load_urdf(self, name: str, path: str, pose: Pose | None = None, **kwargs) -> int:
        """Load a URDF once under ``name`` (a second call returns the same body)."""
        if name in self.bodies:
            return self.bodies[name]
        pos, quat = _pose_to_pybullet(np.eye(4) if pose is None else pose)
        self.bodies[name] = p.loadURDF(path, pos, quat, physicsClientId=self.client_id, **kwargs)
        return self.bodies[name]

    def set_target(self, target: Target, T_wt: Pose, *, disc_radius: float, board: bool) -> None:
        """Set the target and place it at T_wt; build (once per target) its discs and board.

        Each point is a thin disc of colour ``PALETTE_RGBA[i]`` (``vsgym.envs.detect``)
        facing the target frame's -z axis (towards a camera at the desired pose); a
        coplanar target sits on a white board, a non-coplanar one has each disc on a grey
        post reaching the board plane. A ``lazy_target`` world builds them at the next
        ``sync_target`` (a rebuild costs ~6 ms and ~120 kB PyBullet never frees).
        """
        self.target, self.disc_radius = target, disc_radius
        self._wanted_key = (target.name, target.points.tobytes(), disc_radius, board)
        self.move_target(T_wt)

    def move_target(self, T_wt: Pose) -> None:
        """Place the target at ``T_wt`` (world frame); ``target_pose`` keeps it exactly."""
        if self.target is None:
            raise ValueError("set_target before move_target: the world has no target")
        self.target_pose = np.array(T_wt, dtype=float)
        self._target_due = True
        if not self.lazy_target:
            self.sync_target()

    def sync_target(self) -> None:
        """Bring the target's body to ``target`` at ``target_pose`` (before an image)."""
        if not self._target_due:
            return
        key = self._wanted_key
        if key != self._target_key:
            # the last target is parked, not removed: PyBullet never frees the visual shapes
            # of a removed body, so a target changing every episode would leak memory
            self._park_target()
            parked = self._parked.pop(key, None)
            if parked is None:
                self._build_target(self.target, self.disc_radius, board=key[3])
            else:
                self.bodies["target"] = parked[0]
                for link, rgba in parked[1]:
                    p.changeVisualShape(
                        parked[0], link, rgbaColor=rgba, physicsClientId=self.client_id
                    )
            self._target_key = key
        pos, quat = _pose_to_pybullet(self.target_pose)
        p.resetBasePositionAndOrientation(
            self.bodies["target"], pos, quat, physicsClientId=self.client_id
        )
        self._target_due = False

    def _park_target(self) -> None:
        """Keep the target body for its key's return, out of view and transparent.

        TinyRenderer draws every body, even out of view, but skips transparent shapes:
        a parked target costs no rendering. Its link colours are kept for its return.
        """
        if "target" in self.bodies:
            c, body = self.client_id, self.bodies.pop("target")
            p.resetBasePositionAndOrientation(body, _PARKING, [0, 0, 0, 1], physicsClientId=c)
            colours = [(s[1], list(s[7])) for s in p.getVisualShapeData(body, physicsClientId=c)]
            for link, rgba in colours:
                p.changeVisualShape(body, link, rgbaColor=rgba[:3] + [0.0], physicsClientId=c)
            self._parked[self._target_key] = (body, colours)

    def _build_target(self, target: Target, radius: float, board: bool) -> None:
        c = self.client_id
        pts = target.points
        if len(pts) > len(PALETTE_RGBA):
            raise ValueError(f"at most {len(PALETTE_RGBA)} coloured points, got {len(pts)}")
        far_z = pts[:, 2].max() + 0.01  # board plane behind every point (target frame z)
        thickness = DISC_THICKNESS
        disc_vertices, disc_indices = _disc_mesh(radius, thickness)
        shapes, positions = [], []
        for i, X in enumerate(pts):
            shapes.append(
                p.createVisualShape(
                    p.GEOM_MESH,
                    vertices=disc_vertices,
                    indices=disc_indices,
                    rgbaColor=list(PALETTE_RGBA[i]),
                    physicsClientId=c,
                )
            )
            positions.append(list(X))
            post = far_z - X[2] - thickness
            if post > 2 * thickness:
                shapes.append(
                    p.createVisualShape(
                        p.GEOM_CYLINDER,
                        radius=0.25 * radius,
                        length=post,
                        rgbaColor=[0.5, 0.5, 0.5, 1.0],
                        physicsClientId=c,
                    )
                )
                positions.append([X[0], X[1], X[2] + thickness / 2 + post / 2])
        if board:
            lo, hi = pts[:, :2].min(axis=0) - 3 * radius, pts[:, :2].max(axis=0) + 3 * radius
            half = list((hi - lo) / 2) + [0.002]
            shapes.append(
                p.createVisualShape(
                    p.GEOM_BOX,
                    halfExtents=half,
                    rgbaColor=[0.92, 0.92, 0.92, 1.0],
                    physicsClientId=c,
                )
            )
            positions.append(list((hi + lo) / 2) + [far_z + 0.002])
        self.bodies["target"] = p.createMultiBody(
            baseMass=0,
            linkMasses=[0] * len(shapes),
            linkCollisionShapeIndices=[-1] * len(shapes),
            linkVisualShapeIndices=shapes,
            linkPositions=positions,
            linkOrientations=[[0, 0, 0, 1]] * len(shapes),
            linkInertialFramePositions=[[0, 0, 0]] * len(shapes),
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * len(shapes),
            linkParentIndices=[0] * len(shapes),
            linkJointTypes=[p.JOINT_FIXED] * len(shapes),
            linkJointAxis=[[0, 0, 1]] * len(shapes),
            physicsClientId=c,
        )

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps."""
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client_id)

    def close(self) -> None:
        """Disconnect; safe to call twice."""
        if self.client_id >= 0:
            self._finalizer()  # runs _disconnect once, then never again
            self.client_id = -1
            self.bodies.clear()
            self._parked.clear()
