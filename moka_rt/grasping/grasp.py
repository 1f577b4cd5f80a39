"""The grasp value type and the choice of the grasp nearest MOKA's grasp keypoint.

A grasp is top-down (4-DoF): the fingertip centre goes to ``position`` with the fingers pointing
down and the hand turned by ``yaw`` about world z. At yaw 0 the jaws close along world y (the
Panda hand's finger axis); a parallel gripper is symmetric under a half turn, so sampled yaws lie
in [-pi/2, pi/2) and ``yaw + pi`` is the same grasp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from moka_rt.grasping.errors import GraspSelectionError

Pixel = tuple[int, int]
"""Image pixel ``(x, y)``: column, row."""


@dataclass(frozen=True, eq=False)
class Grasp:
    """One top-down parallel-jaw grasp in world coordinates."""

    position: np.ndarray
    """Fingertip centre at closing time, world frame, shape (3,), metres."""
    yaw: float
    """Hand rotation about world z (rad); the jaws close along :func:`closing_axis` of it."""
    width: float
    """Distance between the two contacts (m): the object's width between the jaws."""
    score: float = 1.0
    """Quality in [0, 1], higher is better."""
    contacts: tuple[Pixel, Pixel] | None = None
    """Image pixels of the two jaw contacts, ``None`` for a grasp not sampled from an image."""

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=float).reshape(-1)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"grasp position must be 3 finite numbers, got {self.position!r}")
        object.__setattr__(self, "position", position)


def closing_axis(yaw: float) -> np.ndarray:
    """World-xy unit vector along which the jaws close for a hand at ``yaw``."""
    return np.array([-math.sin(yaw), math.cos(yaw)])


def yaw_for_closing_axis(axis_angle: float) -> float:
    """Hand yaw in [-pi/2, pi/2) whose jaws close along the world-xy direction ``axis_angle``."""
    return axis_angle % math.pi - math.pi / 2


def select_grasp(
    grasps: Sequence[Grasp],
    keypoint_world: np.ndarray,
    max_distance: float = 0.05,
    prefer_within: float = 0.0,
) -> Grasp:
    """The grasp nearest ``keypoint_world`` in the horizontal plane; of the grasps no more than
    ``prefer_within`` metres farther than the nearest, the best scored.

    Horizontal distance because the keypoint is lifted onto the object's top surface while the
    grasp centre sits below it. A little room (``prefer_within``) lets a squarely closing grasp
    beat a slanted one next to it: jaws that close at a slant twist the object as they square
    up on it. Raises :class:`GraspSelectionError` when there is no grasp or the nearest one is
    farther than ``max_distance`` metres, stating the nearest distance.
    """
    keypoint = np.asarray(keypoint_world, dtype=float).reshape(-1)
    if keypoint.shape != (3,):
        raise GraspSelectionError(f"grasp keypoint must be a 3D point, got {keypoint_world!r}")
    if not grasps:
        raise GraspSelectionError("no grasps to choose from (the sampler returned none)")
    centres = np.array([g.position[:2] for g in grasps])
    distances = np.linalg.norm(centres - keypoint[:2], axis=1)
    best = int(np.argmin(distances))
    if distances[best] > max_distance:
        raise GraspSelectionError(
            f"no grasp within {max_distance * 100:.1f} cm of the grasp keypoint "
            f"({keypoint[0]:.3f}, {keypoint[1]:.3f}, {keypoint[2]:.3f}): the nearest of "
            f"{len(grasps)} is {distances[best] * 100:.1f} cm away"
        )
    reach = min(distances[best] + prefer_within, max_distance)
    near = [i for i in range(len(grasps)) if distances[i] <= reach]
    return grasps[max(near, key=lambda i: (grasps[i].score, -distances[i]))]
