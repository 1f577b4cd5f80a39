"""Drives a list of :class:`EEWaypoint` through the world's pose-command interface.

This is how scripted (privileged) solutions are executed: like the real controller, it sends one
fingertip pose command per 5 Hz control period, stamped with the sim time, moving in a straight
line at the waypoint's ``max_speed`` while turning the yaw, then holds each waypoint for its
``settle_s`` (and until the fingertip is within ``tolerance_m``, at most ``reach_timeout_s``).

Orientation: the way to the first waypoint turns (slerp) from the current orientation to top-down
at the waypoint's yaw. With the gripper open that yaw is taken modulo pi (the gripper is
symmetric; the one nearer the arm's heading is used, which keeps joint 7 mid-range); with the
gripper closed (something may be held) it is reached the short way from the current yaw. Each
later waypoint keeps its yaw difference to the previous one (the short way round) and the yaw is
interpolated linearly.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from moka_rt.sim.poses import quat_angle, slerp, top_down_quat, wrap_angle, yaw_of_quat
from moka_rt.sim.tasks.base import EEWaypoint

if TYPE_CHECKING:
    from moka_rt.sim.world import SimWorld

logger = logging.getLogger(__name__)

CONTROL_HZ = 5.0
YAW_SPEED = 1.5
"""Largest yaw rate (rad/s) of a scripted motion."""


HOLDING_WIDTH = 0.075
"""A commanded gripper width below this at the start means something may be held."""


def _first_yaw(waypoint: EEWaypoint, current_yaw: float, holding: bool) -> float:
    """Yaw to turn to for the first waypoint.

    Holding something: the waypoint's yaw reached the short way from the current yaw (a flip
    by pi would turn the held object round). Otherwise the waypoint's yaw or the one pi away,
    whichever is nearer the arm's heading to it (keeps joint 7 near the middle of its range).
    """
    if holding:
        return current_yaw + wrap_angle(waypoint.yaw - current_yaw)
    heading = math.atan2(float(waypoint.pos[1]), float(waypoint.pos[0]))
    return heading + wrap_angle(2 * (waypoint.yaw - heading)) / 2


def run_waypoints(
    world: SimWorld,
    waypoints: list[EEWaypoint],
    *,
    control_hz: float = CONTROL_HZ,
    tolerance_m: float = 0.01,
    reach_timeout_s: float = 2.0,
) -> bool:
    """Execute ``waypoints`` in order; True if each was reached within ``tolerance_m``."""
    period = 1.0 / control_hz
    state = world.robot_state()
    position, quat = state.ee_pos.copy(), state.ee_quat.copy()
    yaw = 0.0
    reached_all = True
    for number, waypoint in enumerate(waypoints):
        goal = np.asarray(waypoint.pos, dtype=float)
        if number == 0:
            holding = world.controller.gripper_width < HOLDING_WIDTH
            goal_yaw = _first_yaw(waypoint, yaw_of_quat(quat), holding)
            turn = quat_angle(quat, top_down_quat(goal_yaw))
        else:
            goal_yaw = yaw + wrap_angle(waypoint.yaw - waypoints[number - 1].yaw)
            turn = abs(goal_yaw - yaw)
        duration = max(
            float(np.linalg.norm(goal - position)) / waypoint.max_speed, turn / YAW_SPEED
        )
        ticks = max(1, math.ceil(duration / period))
        for tick in range(1, ticks + 1):
            fraction = tick / ticks
            if number == 0:
                orientation = slerp(quat, top_down_quat(goal_yaw), fraction)
            else:
                orientation = top_down_quat(yaw + fraction * (goal_yaw - yaw))
            world.set_pose_command(
                position + fraction * (goal - position), orientation, waypoint.gripper, world.time
            )
            world.step(period)
        goal_quat = top_down_quat(goal_yaw)
        waited = 0.0
        while waited < max(waypoint.settle_s, period) or (
            np.linalg.norm(world.robot_state().ee_pos - goal) > tolerance_m
            and waited < waypoint.settle_s + reach_timeout_s
        ):
            world.set_pose_command(goal, goal_quat, waypoint.gripper, world.time)
            world.step(period)
            waited += period
        error = float(np.linalg.norm(world.robot_state().ee_pos - goal))
        if error > tolerance_m:
            logger.warning("waypoint %d not reached: %.3f m away", number, error)
            reached_all = False
        position, quat, yaw = goal, goal_quat, goal_yaw
    return reached_all
