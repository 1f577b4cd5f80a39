"""Small rigid-motion helpers for end-effector targets (quaternions are (w, x, y, z)).

The gripper frame is the ``ee`` site's: z along the fingers (out of the hand), y the direction in
which the fingers open. "Top-down with yaw" means z pointing down (world -z) and the hand turned
by ``yaw`` about world z: ``Rz(yaw) * Rx(pi)``; at yaw 0 the fingers open and close along
world y (the gripper is symmetric, so yaw and yaw + pi grasp alike).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """3 x 3 rotation matrix of a unit quaternion."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """Unit quaternion of a 3 x 3 rotation matrix."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=float).reshape(9))
    return quat


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis times angle, radians)."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = rotvec / angle
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (radians, in [0, pi]) of the rotation between two orientations."""
    dot = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return 2.0 * math.acos(min(1.0, dot))


def top_down_quat(yaw: float) -> np.ndarray:
    """Gripper pointing straight down, turned by ``yaw`` about world z.

    At yaw 0 the gripper frame is the ready pose's: x along world x, fingers opening along world y.
    """
    return quat_multiply(
        np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), np.array([0.0, 1.0, 0.0, 0.0])
    )


def yaw_of_quat(quat: np.ndarray) -> float:
    """Yaw about world z of a gripper orientation (the heading of its x axis)."""
    x_axis = quat_to_mat(quat)[:, 0]
    return math.atan2(x_axis[1], x_axis[0])


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi]."""
    return math.pi - (math.pi - angle) % (2 * math.pi)


def slerp(a: np.ndarray, b: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical interpolation from ``a`` (fraction 0) to ``b`` (fraction 1), shortest way."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if np.dot(a, b) < 0:
        b = -b
    difference = np.empty(3)
    conjugate = np.array([a[0], -a[1], -a[2], -a[3]])
    mujoco.mju_quat2Vel(difference, quat_multiply(conjugate, b), 1.0)
    return quat_multiply(a, quat_from_rotvec(difference * fraction))
