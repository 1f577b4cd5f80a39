"""Ground truth and scripted motion shared by the pick-and-place subtasks."""

from __future__ import annotations

import numpy as np

from moka_rt.sim.tasks import motions
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance

PLACE_CLEARANCE = 0.012
"""The placed object's bottom stops this far (m) above the surface it is put on, then drops."""
PRE_PLACE_HEIGHT = 0.12
"""The pre-contact waypoint is this far (m) above the place target."""
CARRY_LIFT = 0.16
"""How high (m) the object is lifted after the grasp, to clear container walls."""

DIRECTIONS = {
    "forward": np.array([1.0, 0.0, 0.0]),
    "backward": np.array([-1.0, 0.0, 0.0]),
    "left": np.array([0.0, 1.0, 0.0]),
    "right": np.array([0.0, -1.0, 0.0]),
    "upward": np.array([0.0, 0.0, 1.0]),
    "downward": np.array([0.0, 0.0, -1.0]),
}
"""``target_angle`` words as world directions (base.TARGET_ANGLES)."""


def direction_word(vector: np.ndarray) -> str:
    """The ``target_angle`` word closest to ``vector``'s direction."""
    v = np.asarray(vector, dtype=float)
    return max(DIRECTIONS, key=lambda word: float(DIRECTIONS[word] @ v))


def place_affordance(
    grasp: np.ndarray,
    grasp_yaw: float,
    bottom: np.ndarray,
    surface: np.ndarray,
    parts: dict[str, str],
    target_region: tuple[float, ...] = (),
) -> GroundTruthAffordance:
    """Put the object grasped at ``grasp`` down with its ``bottom`` point just above ``surface``
    (anywhere in ``target_region``, a container's floor, is as good)."""
    target = motions.lifted(surface, PLACE_CLEARANCE)
    return GroundTruthAffordance(
        grasp=np.asarray(grasp, dtype=float),
        function=np.asarray(bottom, dtype=float),
        target=target,
        pre_contact=motions.lifted(target, PRE_PLACE_HEIGHT),
        post_contact=motions.lifted(target, 0.005),
        target_angle="downward",
        grasp_yaw=grasp_yaw,
        release=True,
        parts=parts,
        target_region=target_region,
    )


def place_solution(
    gt: GroundTruthAffordance, table_top: float, lift: float = CARRY_LIFT, turn: float = 0.0
) -> list[EEWaypoint]:
    """Grasp at ``gt.grasp``, carry the function point over ``pre_contact``, lower, release.

    ``turn`` (rad) turns the held object about z on the way, e.g. to line it up with a case.
    """
    assert gt.grasp is not None and gt.function is not None and gt.grasp_yaw is not None
    assert gt.target is not None and gt.pre_contact is not None and gt.post_contact is not None
    grasp = motions.grasp_height(gt.grasp, table_top)
    offset = motions.rotate_z(grasp - gt.function, turn)
    yaw = gt.grasp_yaw + turn
    up = max(lift, gt.pre_contact[2] + offset[2] - grasp[2])
    return [
        *motions.pick(grasp, gt.grasp_yaw, lift=up),
        *motions.held_path(
            [gt.pre_contact, gt.target, gt.post_contact],
            offset,
            yaw,
            [motions.CARRY_SPEED, motions.FINE_SPEED, motions.FINE_SPEED],
        ),
        *motions.release(gt.post_contact + offset, yaw),
    ]
