"""The recorded action: the end-effector twist that takes the fingertip from its measured pose
to the commanded one over one control period, plus the commanded gripper opening.

Quaternions are (w, x, y, z); the angular velocity is world-frame, the rotation vector of
``q_target * q_current^-1`` divided by the period (for the top-down gripper this is the yaw
rate about z). Speeds are clipped to the robot side's limits, as the simulated arm clips them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    q = np.asarray(q, dtype=float) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    sin_half = np.linalg.norm(q[1:])
    if sin_half < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * np.arctan2(sin_half, q[0])
    return q[1:] / sin_half * angle


def _clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector * (limit / norm) if norm > limit else vector


def twist_toward(
    position: Sequence[float],
    quaternion: Sequence[float],
    target_position: Sequence[float],
    target_quaternion: Sequence[float],
    period_s: float,
    *,
    max_linear: float = 1.0,
    max_angular: float = 2.5,
) -> tuple[np.ndarray, np.ndarray]:
    """(linear m/s, angular rad/s) that move ``position/quaternion`` to the target in
    ``period_s``, clipped to ``max_linear`` and ``max_angular``."""
    if period_s <= 0:
        raise ValueError(f"control period must be positive, got {period_s} s")
    linear = (np.asarray(target_position, float) - np.asarray(position, float)) / period_s
    relative = quat_multiply(
        np.asarray(target_quaternion, float), quat_conjugate(np.asarray(quaternion, float))
    )
    angular = quat_to_rotvec(relative) / period_s
    return _clip_norm(linear, max_linear), _clip_norm(angular, max_angular)


def action_vector(linear: Sequence[float], angular: Sequence[float], gripper: float) -> np.ndarray:
    """The 7-D ``action`` (float32): ``[vx, vy, vz, wx, wy, wz, gripper]``."""
    if len(linear) != 3 or len(angular) != 3:
        raise ValueError(
            f"a twist has 3 linear and 3 angular values, got {len(linear)} and {len(angular)}"
        )
    return np.asarray([*linear, *angular, gripper], dtype=np.float32)
