"""The eye-in-hand arm: the xArm6 of ``pybullet_data`` with a camera on its last link.

A camera twist (v, omega) in the camera frame is mapped to joint velocities through the
PyBullet Jacobian at the camera's mount point, by damped least squares (which keeps the
joint velocities bounded near singularities), clipped to the joint speed limits and to
what keeps every joint inside its range over the step, then executed either by
PyBullet's velocity motors with physics stepping or, in kinematic mode, by integrating
the joints directly.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pybullet as p

from vsgym._checks import choice, float_array
from vsgym._types import Pose, Twist
from vsgym.envs.world import World
from vsgym.geometry import (
    adjoint,
    invert,
    make_pose,
    quaternion_from_matrix,
    rotation_vector,
    rotation_vector_from_quaternion,
)

__all__ = ["Robot", "XARM6_URDF", "DEFAULT_HAND_EYE"]

XARM6_URDF = "xarm/xarm6_robot_white.urdf"

# Camera 4 cm in front of the flange, looking along the flange's z axis (camera frame
# x right, y down, z forward).
DEFAULT_HAND_EYE: Pose = make_pose(np.eye(3), [0.0, 0.0, 0.04])

ControlMode = Literal["velocity", "kinematic"]
IKSolver = Literal["pybullet", "newton"]


class Robot:
    """The arm and its camera mount.

    Args:
        world: the PyBullet world that holds the arm.
        hand_eye: (4, 4) pose of the camera in the last link's frame (T_link_cam).
        control: "velocity" (motors + physics) or "kinematic" (joint integration).
        damping: damping factor of the least-squares inverse (in m and rad units).
        substeps: physics steps per control step in velocity mode.
        ik: the inverse kinematics of ``inverse_kinematics``: "pybullet" (PyBullet's IK,
            refined by Newton steps: the starts of the README's seeded tables) or
            "newton" (Newton steps from the goal joints, PyBullet's IK where they stall:
            starts within 5e-7 m and rad of "pybullet"'s, resets about 3x faster).
    """

    def __init__(
        self,
        world: World,
        *,
        hand_eye: Pose = DEFAULT_HAND_EYE,
        control: ControlMode = "velocity",
        damping: float = 0.01,
        substeps: int = 8,
        ik: IKSolver = "pybullet",
    ) -> None:
        self.world = world
        self.control = choice("control", control, ("velocity", "kinematic"))
        self.ik = choice("ik", ik, ("pybullet", "newton"))
        self.hand_eye = float_array("hand_eye", hand_eye, (4, 4))
        self.damping = damping
        self.substeps = substeps
        c = world.client_id
        self.body = world.load_urdf("robot", XARM6_URDF, useFixedBase=True)
        info = [
            p.getJointInfo(self.body, j, physicsClientId=c)
            for j in range(p.getNumJoints(self.body, physicsClientId=c))
        ]
        self.joints = [i[0] for i in info if i[2] == p.JOINT_REVOLUTE]
        self.ee_link = self.joints[-1]
        self.lower = np.array([info[j][8] for j in self.joints])
        self.upper = np.array([info[j][9] for j in self.joints])
        self.max_speed = np.array([info[j][11] for j in self.joints])
        self.max_force = np.array([info[j][10] for j in self.joints])
        self.n = len(self.joints)
        self._forces = list(self.max_force)
        # per-call constants of the PyBullet calls and of the DLS, made once
        self._zeros = [0.0] * self.n
        self._zero_velocities = [[0.0]] * self.n
        self._mount_point = self.hand_eye[:3, 3].tolist()
        self._cam_to_link = invert(self.hand_eye)
        self._dls_damping = self.damping**2 * np.eye(6)
        self._twist_map: np.ndarray | None = None  # a mounting error's (set_mount)
        self._motors_idle = False  # whether the motors hold zero velocity already
        self._limit_bounds: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # by margin
        self._ik_limits = dict(
            lowerLimits=self.lower.tolist(),
            upperLimits=self.upper.tolist(),
            jointRanges=(self.upper - self.lower).tolist(),
        )
        self.q = self.joint_positions()  # joint angles, kept current by every motion

    def set_mount(self, hand_eye: Pose, *, nominal: Pose | None = None) -> None:
        """Put the camera at ``hand_eye`` (T_link_cam) on the last link, e.g. per episode.

        ``nominal``: the mount the arm's controller believes in (default ``hand_eye``).
        Twists are given in the nominal camera frame and realised as that frame's
        motion, so the true camera moves by Ad(hand_eye^-1 nominal) of the commanded
        twist: a hand-eye calibration error. Poses and IK are the true camera's.
        """
        self.hand_eye = float_array("hand_eye", hand_eye, (4, 4)).copy()
        self._mount_point = self.hand_eye[:3, 3].tolist()
        self._cam_to_link = invert(self.hand_eye)
        D = self._cam_to_link @ (self.hand_eye if nominal is None else nominal)
        self._twist_map = None if np.array_equal(D, np.eye(4)) else adjoint(D)

    @property
    def dt(self) -> float:
        """Duration of one control step, seconds."""
        return self.substeps * self.world.timestep

    # --- state ------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """Current joint angles (n,)."""
        states = p.getJointStates(self.body, self.joints, physicsClientId=self.world.client_id)
        return np.array([s[0] for s in states])

    def reset_joints(self, q: np.ndarray) -> None:
        """Teleport the arm to joint angles ``q`` with zero velocity."""
        c = self.world.client_id
        self.q = np.array(q, dtype=float)
        # one call for all joints (a fifth of six resetJointState calls)
        p.resetJointStatesMultiDof(
            self.body,
            self.joints,
            targetValues=[[qj] for qj in self.q.tolist()],
            targetVelocities=self._zero_velocities,
            physicsClientId=c,
        )
        if not self._motors_idle:  # the motors keep their command until the next one
            p.setJointMotorControlArray(
                self.body,
                self.joints,
                p.VELOCITY_CONTROL,
                targetVelocities=self._zeros,
                forces=self._forces,
                physicsClientId=c,
            )
            self._motors_idle = True

    def link_pose(self) -> Pose:
        """World pose of the last link (T_w_link)."""
        c = self.world.client_id
        s = p.getLinkState(self.body, self.ee_link, computeForwardKinematics=1, physicsClientId=c)
        r = p.getMatrixFromQuaternion(s[5], physicsClientId=c)
        x, y, z = s[4]
        # the matrix of make_pose(R, t), built from one list
        return np.array(
            [r[0], r[1], r[2], x, r[3], r[4], r[5], y, r[6], r[7], r[8], z, 0.0, 0.0, 0.0, 1.0]
        ).reshape(4, 4)

    def camera_pose(self) -> Pose:
        """World pose of the camera, T_wc (camera frame x right, y down, z forward)."""
        return self.link_pose() @ self.hand_eye

    def at_joint_limit(self, margin: float = 1e-3) -> bool:
        """Whether a joint is within ``margin`` rad of its range's end."""
        bounds = self._limit_bounds.get(margin)
        if bounds is None:
            bounds = self._limit_bounds[margin] = (self.lower + margin, self.upper - margin)
        q = self.q
        return np.count_nonzero((q <= bounds[0]) | (q >= bounds[1])) > 0

    # --- kinematics -------------------------------------------------------------------
    def jacobian(self, q: np.ndarray | None = None) -> np.ndarray:
        """(6, n) Jacobian mapping joint rates to the camera's (v, omega) in the world frame."""
        q = self.joint_positions() if q is None else q
        zeros = self._zeros
        lin, ang = p.calculateJacobian(
            self.body,
            self.ee_link,
            self._mount_point,
            np.asarray(q, dtype=float).tolist(),
            zeros,
            zeros,
            physicsClientId=self.world.client_id,
        )
        return np.array(lin + ang)  # the rows of both tuples at once

    def joint_velocities(self, twist: Twist, T_wc: Pose | None = None) -> np.ndarray:
        """Joint rates (n,) realising the camera twist (camera frame), DLS and limits applied.

        ``T_wc``: the current camera pose, if the caller has it (saves a query).
        """
        twist = np.asarray(twist, dtype=float)
        if self._twist_map is not None:  # commanded in the nominal camera frame
            twist = self._twist_map @ twist
        q = self.q
        R = (self.camera_pose() if T_wc is None else T_wc)[:3, :3]
        V_world = np.concatenate((R @ twist[:3], R @ twist[3:]))
        J = self.jacobian(q)
        qd = J.T @ _solve(J @ J.T + self._dls_damping, V_world)
        # common scaling keeps the direction of motion when a joint saturates
        scale = np.maximum.reduce(np.abs(qd) / self.max_speed)
        if scale > 1:
            qd = qd / scale
        dt = self.dt
        # np.clip(qd, lo, hi), without its Python wrappers
        return np.minimum(np.maximum(qd, (self.lower - q) / dt), (self.upper - q) / dt)

    def apply_twist(self, twist: Twist, T_wc: Pose | None = None) -> None:
        """Execute the camera twist for one control step (``dt`` seconds).

        ``T_wc``: the current camera pose, if the caller has it (saves a query).
        """
        qd = self.joint_velocities(twist, T_wc)
        if self.control == "kinematic":
            self.reset_joints(self.q + qd * self.dt)
            return
        p.setJointMotorControlArray(
            self.body,
            self.joints,
            p.VELOCITY_CONTROL,
            targetVelocities=qd.tolist(),
            forces=self._forces,
            physicsClientId=self.world.client_id,
        )
        self._motors_idle = False
        self.world.step(self.substeps)
        self.q = self.joint_positions()

    def inverse_kinematics(
        self, T_wc: Pose, q0: np.ndarray | None = None, iters: int = 200
    ) -> tuple[np.ndarray, float]:
        """Joint angles placing the camera at T_wc, and the residual pose error (m + rad).

        ``ik="pybullet"``: PyBullet's IK on the last link from ``q0`` (default the joints
        now; ``iters`` iterations), refined by damped Newton steps on the camera pose
        (PyBullet's solver alone is approximate). ``ik="newton"``: the Newton steps from
        ``q0`` first, which converge in a few for a start near it, as the servo envs
        draw; PyBullet's IK only where they stall (a far pose, a joint limit).
        """
        saved = self.q  # reset_joints keeps it current
        q0 = saved if q0 is None else np.array(q0, dtype=float)
        q, err = None, np.inf
        if self.ik == "newton":
            q, err = self._newton(T_wc, q0)
        if err >= _NEWTON_CONVERGED:
            q, err = self._pybullet_ik(T_wc, q0, iters)
        self.reset_joints(saved)
        return q, err

    def _pybullet_ik(self, T_wc: Pose, q0: np.ndarray, iters: int) -> tuple[np.ndarray, float]:
        """PyBullet's IK from ``q0`` (its rest pose), then up to 50 Newton steps."""
        c = self.world.client_id
        T_link = T_wc @ self._cam_to_link
        pos, quat = T_link[:3, 3].tolist(), quaternion_from_matrix(T_link[:3, :3]).tolist()
        self.reset_joints(q0)
        q = np.array(
            p.calculateInverseKinematics(
                self.body,
                self.ee_link,
                pos,
                quat,
                restPoses=self.q.tolist(),
                maxNumIterations=iters,
                residualThreshold=1e-6,
                physicsClientId=c,
                **self._ik_limits,
            )
        )
        q = np.minimum(np.maximum(q, self.lower), self.upper)  # np.clip without its wrappers
        err = np.inf
        for _ in range(50):
            err, e = self._pose_residual(T_wc, q, _scipy_rotation_vector)
            if err < _IK_TOLERANCE:
                break
            q = self._newton_step(q, e)
        return q, err

    def _newton(self, T_wc: Pose, q: np.ndarray) -> tuple[np.ndarray, float]:
        """The best joints of up to 12 damped Newton steps from ``q``, and their pose error.

        The steps stay in the joint limits and stop where the error no longer falls.
        """
        best = (q, np.inf)
        for _ in range(12):
            err, e = self._pose_residual(T_wc, q, rotation_vector)
            if err >= best[1]:  # at the floor of PyBullet's kinematics (1-2e-7), or lost
                break
            best = (q, err)
            if err < _IK_TOLERANCE:
                break
            q = self._newton_step(q, e)
        return best

    def _pose_residual(self, T_wc: Pose, q: np.ndarray, log) -> tuple[float, np.ndarray]:
        """The camera's pose error at joints ``q``: m + rad, and (dp, dr) (6,).

        ``log``: the rotation vector of a rotation matrix. Leaves the arm at ``q``.
        """
        self.reset_joints(q)
        T = self.camera_pose()
        dp = T_wc[:3, 3] - T[:3, 3]
        dr = log(T_wc[:3, :3] @ T[:3, :3].T)
        # np.linalg.norm of a vector is sqrt(x.dot(x)): the same without its wrapper
        return math.sqrt(dp.dot(dp)) + math.sqrt(dr.dot(dr)), np.concatenate((dp, dr))

    def _newton_step(self, q: np.ndarray, e: np.ndarray) -> np.ndarray:
        """One damped Newton step from ``q`` on the pose error ``e``, in the joint limits."""
        J = self.jacobian(q)
        step = J.T @ _solve(J @ J.T + _NEWTON_DAMPING, e)
        return np.minimum(np.maximum(q + step, self.lower), self.upper)


def _scipy_rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector of R, scipy's bit for bit: the ``ik="pybullet"`` path's bits."""
    return rotation_vector_from_quaternion(quaternion_from_matrix(R))


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(A, b)`` for one damped (positive definite) system, bit for bit.

    Its LAPACK kernel without the wrapper, a third of its 6 us: the systems here are
    J J^T plus a damping, never singular, so the wrapper's singularity error cannot occur.
    """
    if _SOLVE1 is None:  # a NumPy without this private kernel
        return np.linalg.solve(A, b)
    return _SOLVE1(A, b, signature="dd->d")


_SOLVE1 = getattr(getattr(np.linalg, "_umath_linalg", None), "solve1", None)


_IK_TOLERANCE = 1e-7
"""Pose error (m + rad) at which the Newton steps stop."""
_NEWTON_CONVERGED = 1e-6
"""``ik="newton"``: the pose error of the Newton steps from ``q0`` under which PyBullet's
IK is not needed (the floor of PyBullet's kinematics, where the steps stall, is 1-2e-7)."""
_NEWTON_DAMPING = 1e-6 * np.eye(6)
