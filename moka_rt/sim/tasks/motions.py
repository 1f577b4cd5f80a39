"""Scripted end-effector motions (pick, carry, place, push, press) from privileged state.

Every scripted solution is a chain of these primitives. Gripper openings change only at
waypoints where the fingertip stands still, so it does not matter whether the world applies a
waypoint's opening on the way to it or once it is reached.
"""

from __future__ import annotations

import numpy as np

from moka_rt.sim.tasks.base import EEWaypoint

OPEN = 0.08
"""Gripper fully open (m)."""
CLOSED = 0.0
"""Gripper commanded shut: the squeeze force is the actuator's force limit."""
APPROACH = 0.10
"""Height above a grasp or contact point from which the fingertip descends (m)."""
FINGER_CLEARANCE = 0.0125
"""Lowest fingertip-centre height above the table (m): the pads reach 9 mm below it and the
world clips the fingertip at 12 mm."""
CLOSE_SETTLE_S = 0.6
"""Time to hold still while the fingers close or open (s)."""
FINE_SPEED = 0.08
"""Fingertip speed (m/s) near contact: descending on a grasp, pushing, sweeping."""
CARRY_SPEED = 0.2
"""Fingertip speed (m/s) for free-space moves."""

FINGERS_CLOSE_ALONG_AT_ZERO_YAW = np.pi / 2
"""Direction (rad about z) along which the fingers close when the gripper's yaw is 0: world y."""


def wrap_half_turn(angle: float) -> float:
    """``angle`` folded into (-pi/2, pi/2]: a parallel gripper is symmetric under a half turn."""
    a = (angle + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if np.isclose(a, -np.pi / 2) else a)


def yaw_closing_along(direction: float) -> float:
    """Gripper yaw (rad) whose fingers close along the horizontal ``direction`` (rad)."""
    return wrap_half_turn(direction - FINGERS_CLOSE_ALONG_AT_ZERO_YAW)


def lifted(point: np.ndarray, dz: float) -> np.ndarray:
    """``point`` raised by ``dz``."""
    return np.asarray(point, dtype=float) + np.array([0.0, 0.0, dz])


def pick(grasp: np.ndarray, yaw: float, lift: float = 0.12) -> list[EEWaypoint]:
    """Open above ``grasp``, descend, close, and lift by ``lift``."""
    above = lifted(grasp, APPROACH)
    return [
        EEWaypoint(above, yaw, OPEN, max_speed=CARRY_SPEED),
        EEWaypoint(np.asarray(grasp, dtype=float), yaw, OPEN, settle_s=0.2, max_speed=FINE_SPEED),
        EEWaypoint(np.asarray(grasp, dtype=float), yaw, CLOSED, settle_s=CLOSE_SETTLE_S),
        EEWaypoint(lifted(grasp, lift), yaw, CLOSED, max_speed=FINE_SPEED),
    ]


def release(at: np.ndarray, yaw: float, retreat: float = 0.10) -> list[EEWaypoint]:
    """Open at ``at`` and move straight up by ``retreat``."""
    at = np.asarray(at, dtype=float)
    return [
        EEWaypoint(at, yaw, OPEN, settle_s=CLOSE_SETTLE_S),
        EEWaypoint(lifted(at, retreat), yaw, OPEN, max_speed=CARRY_SPEED),
    ]


def held_path(
    path: list[np.ndarray], offset: np.ndarray, yaw: float, speeds: list[float]
) -> list[EEWaypoint]:
    """Move a held object's function point along ``path``: the fingertip is at point + offset."""
    return [
        EEWaypoint(np.asarray(p, dtype=float) + offset, yaw, CLOSED, max_speed=v)
        for p, v in zip(path, speeds, strict=True)
    ]


def push(
    pre: np.ndarray, target: np.ndarray, post: np.ndarray, yaw: float, retreat: float = 0.08
) -> list[EEWaypoint]:
    """Closed fingertip: above ``pre``, down to it, through ``target`` to ``post``, back up."""
    pre, target, post = (np.asarray(p, dtype=float) for p in (pre, target, post))
    return [
        EEWaypoint(lifted(pre, APPROACH), yaw, CLOSED, settle_s=0.3, max_speed=CARRY_SPEED),
        EEWaypoint(pre, yaw, CLOSED, max_speed=FINE_SPEED),
        EEWaypoint(target, yaw, CLOSED, max_speed=FINE_SPEED),
        EEWaypoint(post, yaw, CLOSED, settle_s=0.3, max_speed=FINE_SPEED),
        EEWaypoint(lifted(post, retreat), yaw, CLOSED, max_speed=CARRY_SPEED),
    ]


def rotate_z(vector: np.ndarray, angle: float) -> np.ndarray:
    """``vector`` rotated by ``angle`` about world z."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = vector
    return np.array([c * x - s * y, s * x + c * y, z])


def grasp_height(point: np.ndarray, table_top: float) -> np.ndarray:
    """``point`` raised, if needed, so the fingers stay above the table when grasping there."""
    p = np.asarray(point, dtype=float).copy()
    p[2] = max(p[2], table_top + FINGER_CLEARANCE)
    return p
