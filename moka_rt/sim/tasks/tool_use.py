"""Scripted motion for using a grasped tool: its function point follows pre -> target -> post.

The tool is grasped top-down, turned about z to the heading the motion needs (the grasp is
rigid, so the function point turns about the grasp point with it), then swept along the path.
"""

from __future__ import annotations

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions
from moka_rt.sim.tasks.base import EEWaypoint

HOVER = 0.05
"""The function point approaches ``pre_contact`` from this far (m) above it."""
EE_SITE = "ee"
"""The world's fingertip-centre site (moka_rt.sim.panda.EE_SITE), read for a tool already held."""


def top_down_axes(yaw: float) -> np.ndarray:
    """Columns: the world directions of the hand's x, y, z axes when top-down at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def first_yaw_as_run(position: np.ndarray, yaw: float) -> float:
    """The yaw the world's scripted runner turns to for a first waypoint (modulo pi, nearest the
    arm's heading to ``position``), mirroring ``moka_rt.sim.scripted``."""
    heading = float(np.arctan2(position[1], position[0]))
    return heading + wrap_turn(2 * (yaw - heading)) / 2


def held_tool_solution(
    data: mujoco.MjData,
    tool: str,
    function_site: str,
    heading: float,
    path: list[np.ndarray],
    *,
    release: bool,
) -> list[EEWaypoint]:
    """Like :func:`tool_solution` for a tool already in the gripper (held since the last subtask).

    The tool's pose in the hand frame is read now (the hand may point anywhere, e.g. at the
    neutral pose); the motion first turns the hand top-down, then to the yaw that gives the tool
    ``heading``, then moves the function point along ``path``.
    """
    ee = data.site(EE_SITE)
    hand = ee.xmat.reshape(3, 3)
    tool_x = hand.T @ data.body(tool).xmat.reshape(3, 3)[:, 0]
    offset_in_hand = hand.T @ (data.site(function_site).xpos - ee.xpos)
    start = ee.xpos.copy()
    first = first_yaw_as_run(start, 0.0)
    heading_at_first = first + float(np.arctan2(-tool_x[1], tool_x[0]))
    yaw = first + wrap_turn(heading - heading_at_first)
    offset = -(top_down_axes(yaw) @ offset_in_hand)
    pre = np.asarray(path[0], dtype=float)
    hover = motions.lifted(pre, HOVER) + offset
    waypoints = [
        EEWaypoint(start, first, motions.CLOSED, settle_s=0.3, max_speed=0.1),
        EEWaypoint(
            np.array([*hover[:2], max(hover[2], start[2])]),
            yaw,
            motions.CLOSED,
            max_speed=motions.CARRY_SPEED,
        ),
        EEWaypoint(hover, yaw, motions.CLOSED, max_speed=motions.CARRY_SPEED),
        *motions.held_path(
            list(path), offset, yaw, [motions.FINE_SPEED, motions.FINE_SPEED, motions.FINE_SPEED]
        ),
    ]
    end = np.asarray(path[-1], dtype=float) + offset
    if release:
        return [*waypoints, *motions.release(end, yaw)]
    return [*waypoints, EEWaypoint(motions.lifted(end, 0.06), yaw, motions.CLOSED, settle_s=0.2)]


def wrap_turn(angle: float) -> float:
    """``angle`` folded into (-pi, pi]."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def tool_solution(
    grasp: np.ndarray,
    function: np.ndarray,
    tool_yaw: float,
    grasp_yaw: float,
    heading: float,
    path: list[np.ndarray],
    *,
    held: bool,
    release: bool,
    table_top: float,
    lift: float = 0.08,
) -> list[EEWaypoint]:
    """Waypoints that grasp the tool (unless ``held``) and move its function point along ``path``.

    ``tool_yaw`` is the tool's heading now and ``heading`` the one it must have while the
    function point follows ``path`` (``pre_contact, target, post_contact``); ``grasp_yaw`` is the
    gripper yaw of the grasp (the current one when ``held``).
    """
    grasp = np.asarray(grasp, dtype=float) if held else motions.grasp_height(grasp, table_top)
    turn = wrap_turn(heading - tool_yaw)
    yaw = grasp_yaw + turn
    local = motions.rotate_z(np.asarray(function, dtype=float) - grasp, -tool_yaw)
    offset = -motions.rotate_z(local, heading)
    waypoints = [] if held else motions.pick(grasp, grasp_yaw, lift=lift)
    start = grasp if held else motions.lifted(grasp, lift)
    pre = np.asarray(path[0], dtype=float)
    hover = motions.lifted(pre, HOVER) + offset
    waypoints += [
        EEWaypoint(motions.lifted(start, 0.0), grasp_yaw, motions.CLOSED, max_speed=0.1),
        EEWaypoint(
            np.array([*hover[:2], max(hover[2], start[2])]),
            yaw,
            motions.CLOSED,
            max_speed=motions.CARRY_SPEED,
        ),
        EEWaypoint(hover, yaw, motions.CLOSED, max_speed=motions.CARRY_SPEED),
        *motions.held_path(
            list(path), offset, yaw, [motions.FINE_SPEED, motions.FINE_SPEED, motions.FINE_SPEED]
        ),
    ]
    end = np.asarray(path[-1], dtype=float) + offset
    if release:
        waypoints += motions.release(end, yaw)
    else:
        waypoints.append(EEWaypoint(motions.lifted(end, 0.06), yaw, motions.CLOSED, settle_s=0.2))
    return waypoints
