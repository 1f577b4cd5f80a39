"""Top-down gripper poses: yaw arithmetic and the quaternion of a hand pointing down.

Convention (shared with :mod:`moka_rt.grasping.grasp`): the hand points its fingers down
(hand z = world -z) and is turned by ``yaw`` about world z; at yaw 0 the hand's x axis is world
+x and the jaws close along world y. Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi]."""
    return math.remainder(angle, 2 * math.pi)


def nearest_equivalent(angle: float, reference: float, period: float = 2 * math.pi) -> float:
    """The angle ``angle + k * period`` closest to ``reference``."""
    return reference + math.remainder(angle - reference, period)


def rotate_z(vector: np.ndarray, yaw: float) -> np.ndarray:
    """``vector`` (2D or 3D) rotated by ``yaw`` about world z."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.array(vector, dtype=float)
    out[0], out[1] = c * vector[0] - s * vector[1], s * vector[0] + c * vector[1]
    return out


def top_down_quaternion(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of the hand pointing down turned by ``yaw``: Rz(yaw) Rx(pi)."""
    return np.array([0.0, math.cos(yaw / 2), math.sin(yaw / 2), 0.0])


def yaw_from_quaternion(quaternion: np.ndarray) -> float:
    """Yaw of the top-down hand pose nearest to the hand's orientation (w, x, y, z).

    For a top-down hand this is the heading of its x axis in the world's xy plane. For a tilted
    hand (e.g. at a neutral pose with the fingers pointing forward) the x axis can point nearly
    straight up, and its heading says nothing: the top-down pose ``Rz(yaw) Rx(pi)`` that needs
    the least rotation is ``(0, cos(yaw/2), sin(yaw/2), 0)`` with ``yaw = 2 atan2(y, x)``.
    """
    _, x, y, _ = (float(q) for q in quaternion)
    if abs(x) < 1e-9 and abs(y) < 1e-9:
        return 0.0
    return wrap_angle(2 * math.atan2(y, x))
