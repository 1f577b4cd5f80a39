"""From an affordance and a grasp to the fingertip poses that perform the subtask.

With a grasp: open, go above the grasp, descend, close, lift to a safe height; the function
point is then rigidly attached to the hand (its offset from the grasp, expressed in the hand
frame at grasp time), and the hand turns so the grasp->function axis points along
``target_angle`` while the function point visits pre-contact, target and post-contact; finally
release (if the task says so) and retreat up. With nothing grasped the function point is the
fingertip centre of the closed gripper.

A motion that starts where the object is (the first waypoint within ``drag_radius`` of where
the grasp holds it, e.g. pulling a plug out of its port along the table) is a drag: no lift
and no transport, the closed hand moves straight on from the grasp through the waypoints
(lifting first would wrench a plug up against its port). A function point within
``same_point_radius`` of the grasp is the grasp point itself: it has no axis to turn.

Yaw: the gripper is symmetric under a half turn, so the grasp yaw may be taken ``+- pi``; the
planner picks the grasp yaw and the carrying yaw that need the least turning from
``start_yaw`` within the yaw limits, and turns as far as the limits allow when they bind.
``upward``/``downward`` cannot be reached with a 4-DoF top-down hand: the grasp yaw is kept
and the function point's vertical offset stays as grasped.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np

from moka_rt.grasping.grasp import Grasp
from moka_rt.motion.affordance import TARGET_DIRECTIONS, Affordance3D
from moka_rt.motion.errors import PathPlanningError
from moka_rt.motion.pose import rotate_z, wrap_angle

logger = logging.getLogger(__name__)


class Phase(StrEnum):
    """What a path pose is for; equal to its plain string name."""

    PRE_GRASP = "pre_grasp"
    DESCEND = "descend"
    CLOSE = "close"
    LIFT = "lift"
    TRANSPORT = "transport"
    """At safe height above the first waypoint, turned to the carrying yaw."""
    PRE_CONTACT = "pre_contact"
    TARGET = "target"
    POST_CONTACT = "post_contact"
    RELEASE = "release"
    RETREAT = "retreat"
    NEUTRAL = "neutral"
    SCRIPTED = "scripted"


@dataclass(frozen=True, eq=False)
class PathPose:
    """One fingertip target: reach it in a straight line, then hold for ``settle_s``."""

    position: np.ndarray
    """Fingertip centre, world frame, shape (3,), metres."""
    yaw: float
    """Hand yaw about world z (rad), not wrapped: consecutive yaws are continuous."""
    gripper: float
    """Commanded opening (m) from the moment the motion to this pose starts."""
    phase: Phase
    settle_s: float = 0.0
    max_speed: float | None = None
    """Fingertip speed limit (m/s) on the way here; ``None``: the trajectory's limits."""

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=float).reshape(-1)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise PathPlanningError(f"path pose position must be 3 finite numbers: {self}")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "phase", Phase(self.phase))


@dataclass(frozen=True)
class PathConfig:
    """Gripper openings, settle times, speeds and limits of :func:`plan_path`."""

    open_width: float = 0.08
    closed_width: float = 0.0
    close_settle_s: float = 1.3
    """Time to hold still while the jaws close: a Panda hand closes at about 0.1 m/s, so a full
    0.08 m stroke onto a thin part takes most of a second, and the squeeze needs a moment more."""
    release_settle_s: float = 0.5
    grasp_margin: float = 0.012
    """Before a grasp the jaws open to the grasp width plus twice this (at most ``open_width``):
    a jaw opened wide lands on the neighbouring part of the object (the other bar of a pair of
    glasses) instead of beside the part to grasp."""
    release_margin: float = 0.03
    """When letting go, the jaws open to the grasp width plus this, not fully: fingers that
    open wide inside a container push on its walls and can drag it along on the way up."""
    descend_speed: float = 0.08
    """Speed of the last approach to a grasp and to a waypoint from safe height."""
    contact_speed: float = 0.10
    """Speed while the function point moves from pre-contact through target to post-contact."""
    lift_speed: float = 0.12
    """Fingertip speed while lifting a freshly grasped object."""
    retreat_height: float = 0.10
    drag_radius: float = 0.03
    """A first waypoint this close (m) to the held function point is reached without lifting."""
    same_point_radius: float = 0.02
    """A function point this close (m, horizontally) to the grasp has no direction to turn."""
    yaw_limits: tuple[float, float] = (-2.0, 3.4)
    """Hand yaws (rad) the arm reaches pointing down. For the Panda, yaw ~ pi/4 - q7 + q1 with
    q7 in +-2.8973 gives [-2.11, 3.68] at q1 = 0; these defaults keep a margin. Tune them to
    the robot's hand frame."""
    floor_z: float | None = None
    """Lowest fingertip height allowed (e.g. table top + 5 mm); ``None``: no floor."""

    def __post_init__(self) -> None:
        low, high = self.yaw_limits
        if not high - low > math.pi:
            raise PathPlanningError(
                f"yaw_limits {self.yaw_limits} must span more than pi so every grasp fits"
            )


class _Waypoint(Protocol):
    pos: np.ndarray
    yaw: float
    gripper: float
    settle_s: float
    max_speed: float


def plan_path(
    affordance: Affordance3D,
    grasp: Grasp | None,
    *,
    safe_z: float,
    approach_height: float = 0.10,
    start_yaw: float = 0.0,
    config: PathConfig | None = None,
) -> list[PathPose]:
    """The fingertip poses that perform ``affordance``, in order.

    ``grasp`` is the grasp to execute (``None`` when the affordance has no grasp keypoint),
    ``safe_z`` the world height clear of everything (:func:`safe_height_from_depth`),
    ``approach_height`` how far above the grasp or first waypoint the final approach starts,
    ``start_yaw`` the hand's current yaw.
    """
    cfg = config or PathConfig()
    if affordance.grasp is not None and grasp is None:
        raise PathPlanningError(
            "the affordance has a grasp keypoint but no grasp was given: sample one with "
            "AntipodalGraspSampler and select_grasp, or use Affordance3D.known_grasp()"
        )
    if grasp is None:
        return _push_path(affordance, safe_z, approach_height, _clamp_yaw(start_yaw, cfg), cfg)
    return _grasp_path(affordance, grasp, safe_z, approach_height, start_yaw, cfg)


def _grasp_path(
    aff: Affordance3D,
    grasp: Grasp,
    safe_z: float,
    approach: float,
    start_yaw: float,
    cfg: PathConfig,
) -> list[PathPose]:
    # Without a function keypoint the grasp keypoint is the point that is moved: a waypoint at
    # its ``same`` height keeps the object at its height (the fingertip holds it lower down).
    function = next(p for p in (aff.function, aff.grasp, grasp.position) if p is not None)
    offset_world = function - grasp.position
    axis = offset_world[:2] if np.linalg.norm(offset_world[:2]) >= cfg.same_point_radius else None
    grasp_yaw, carry_yaw = _choose_yaws(
        grasp.yaw, axis, aff.target_angle, start_yaw, cfg, aff.place_turn
    )
    offset_hand = rotate_z(offset_world, -grasp_yaw)
    hang = max(0.0, -offset_world[2])  # how far the function point hangs below the fingertip
    g = grasp.position
    above = max(safe_z, g[2] + approach)
    opening = min(cfg.open_width, grasp.width + 2 * cfg.grasp_margin)
    poses = [
        PathPose(np.array([g[0], g[1], above]), grasp_yaw, opening, Phase.PRE_GRASP),
        PathPose(g, grasp_yaw, opening, Phase.DESCEND, max_speed=cfg.descend_speed),
        PathPose(g, grasp_yaw, cfg.closed_width, Phase.CLOSE, settle_s=cfg.close_settle_s),
    ]
    waypoints = aff.waypoints()
    release_width = min(cfg.open_width, grasp.width + cfg.release_margin)
    if waypoints and _is_drag(waypoints[0][1], function, grasp_yaw, carry_yaw, cfg):
        visits = _visit(waypoints, offset_hand, carry_yaw, None, cfg)
        return (
            poses
            + visits
            + _release_and_retreat(aff.release, visits[-1], safe_z, hang, cfg, True, release_width)
        )
    poses += [
        PathPose(
            np.array([g[0], g[1], above + hang]),
            grasp_yaw,
            cfg.closed_width,
            Phase.LIFT,
            max_speed=cfg.lift_speed,
        ),
    ]
    if not waypoints:
        return poses + _release_and_retreat(
            aff.release, poses[-1], safe_z, hang, cfg, False, release_width
        )
    poses += _visit(waypoints, offset_hand, carry_yaw, above + hang, cfg)
    return poses + _release_and_retreat(
        aff.release, poses[-1], safe_z, hang, cfg, True, release_width
    )


def _push_path(
    aff: Affordance3D, safe_z: float, approach: float, yaw: float, cfg: PathConfig
) -> list[PathPose]:
    waypoints = aff.waypoints()
    if not waypoints:
        raise PathPlanningError(
            "nothing to do: the affordance has neither a grasp nor pre-contact/target/"
            "post-contact points"
        )
    first = waypoints[0][1]
    travel = max(safe_z, first[2] + approach)
    poses = _visit(waypoints, np.zeros(3), yaw, travel, cfg)
    return poses + _release_and_retreat(False, poses[-1], safe_z, 0.0, cfg, True)


def _is_drag(
    first: np.ndarray, function: np.ndarray, grasp_yaw: float, carry_yaw: float, cfg: PathConfig
) -> bool:
    """Whether the first waypoint is where the held function point already is, unturned."""
    near = float(np.linalg.norm(first - function)) <= cfg.drag_radius
    return near and abs(carry_yaw - grasp_yaw) < 1e-6


def _visit(
    waypoints: list[tuple[str, np.ndarray]],
    offset_hand: np.ndarray,
    yaw: float,
    travel_z: float | None,
    cfg: PathConfig,
) -> list[PathPose]:
    """Transport at ``travel_z`` above the first waypoint (none when ``None``: the hand is
    already there), then the function point (fingertip plus ``offset_hand`` turned by ``yaw``)
    through every waypoint."""
    offset = rotate_z(offset_hand, yaw)
    gripper = cfg.closed_width
    fingertips = [(name, point - offset) for name, point in waypoints]
    first = fingertips[0][1]
    poses = []
    if travel_z is not None:
        poses.append(
            PathPose(np.array([first[0], first[1], travel_z]), yaw, gripper, Phase.TRANSPORT)
        )
    for k, (name, tip) in enumerate(fingertips):
        if cfg.floor_z is not None and tip[2] < cfg.floor_z:
            logger.warning(
                "%s: fingertip %.3f m would go below the floor %.3f m; the function point "
                "stops %.1f mm short",
                name,
                tip[2],
                cfg.floor_z,
                (cfg.floor_z - tip[2]) * 1000,
            )
            tip = np.array([tip[0], tip[1], cfg.floor_z])
        speed = cfg.descend_speed if k == 0 and travel_z is not None else cfg.contact_speed
        poses.append(PathPose(tip, yaw, gripper, Phase(name), max_speed=speed))
    return poses


def _release_and_retreat(
    release: bool,
    last: PathPose,
    safe_z: float,
    hang: float,
    cfg: PathConfig,
    retreat: bool,
    release_width: float | None = None,
) -> list[PathPose]:
    poses = []
    width = cfg.open_width if release_width is None else release_width
    if release:
        poses.append(PathPose(last.position, last.yaw, width, Phase.RELEASE, cfg.release_settle_s))
        hang = 0.0
    if retreat or release:
        up = max(last.position[2] + cfg.retreat_height, safe_z + hang)
        gripper = width if release else last.gripper
        top = np.array([last.position[0], last.position[1], up])
        poses.append(PathPose(top, last.yaw, gripper, Phase.RETREAT))
    return poses


def _clamp_yaw(yaw: float, cfg: PathConfig) -> float:
    low, high = cfg.yaw_limits
    return min(max(yaw, low), high)


def _choose_yaws(
    grasp_yaw: float,
    offset_xy: np.ndarray | None,
    angle: str,
    start_yaw: float,
    cfg: PathConfig,
    place_turn: float = 0.0,
) -> tuple[float, float]:
    """Grasp yaw (``grasp_yaw + k pi``) and carrying yaw with the least total turning.

    The carrying yaw turns the grasp->function axis (``offset_xy`` at grasp time) onto the
    ``target_angle`` direction; without a direction or axis (``None``) it is the grasp yaw
    turned by ``place_turn``.
    """
    low, high = cfg.yaw_limits
    direction = TARGET_DIRECTIONS[angle]
    if direction is None or offset_xy is None or np.linalg.norm(offset_xy) < 1e-3:
        turn = place_turn
    else:
        turn = wrap_angle(
            math.atan2(direction[1], direction[0]) - math.atan2(offset_xy[1], offset_xy[0])
        )
    candidates = []
    for k, m in itertools.product(range(-2, 3), range(-1, 2)):
        yaw0 = grasp_yaw + k * math.pi
        if low <= yaw0 <= high:
            carry = yaw0 + turn + 2 * math.pi * m
            overshoot = max(low - carry, carry - high, 0.0)
            turning = abs(yaw0 - start_yaw) + abs(carry - yaw0)
            candidates.append(((overshoot, turning), yaw0, carry))
    if not candidates:
        raise PathPlanningError(f"no yaw {grasp_yaw} + k*pi lies inside {cfg.yaw_limits}")
    (overshoot, _), yaw0, carry = min(candidates, key=lambda c: c[0])
    if overshoot > 1e-9:
        logger.warning(
            "target_angle %r needs %.2f rad more hand turn than the yaw limits %s allow: "
            "the tool will point that far off",
            angle,
            overshoot,
            cfg.yaw_limits,
        )
    return yaw0, min(max(carry, low), high)


def plan_neutral_path(
    position: np.ndarray,
    yaw: float,
    neutral_position: np.ndarray,
    neutral_yaw: float,
    *,
    safe_z: float,
    gripper: float,
) -> list[PathPose]:
    """Up to ``safe_z`` (if below it), then to the neutral pose (out of the camera's view)."""
    position = np.asarray(position, dtype=float)
    up = np.array([position[0], position[1], max(position[2], safe_z)])
    poses = []
    if up[2] > position[2] + 1e-4:
        poses.append(PathPose(up, yaw, gripper, Phase.RETREAT))
    return [*poses, PathPose(neutral_position, neutral_yaw, gripper, Phase.NEUTRAL)]


def path_from_waypoints(waypoints: Sequence[_Waypoint]) -> list[PathPose]:
    """Path poses of a scripted solution's :class:`moka_rt.sim.tasks.base.EEWaypoint` list."""
    return [
        PathPose(w.pos, w.yaw, w.gripper, Phase.SCRIPTED, w.settle_s, w.max_speed)
        for w in waypoints
    ]
