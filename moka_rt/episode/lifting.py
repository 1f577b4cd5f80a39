"""Lift a validated motion reply to a 3D affordance (DESIGN.md section 1, step 6).

Keypoints are the chosen marks' pixels deprojected with the frame's depth on their object's
mask. Waypoints come from their tiles: the motion's horizontal direction ``d`` runs from the
pre-contact tile to the post-contact tile; the pre-contact point is the point of its tile
nearest to ``anchor - approach_distance * d`` and the post-contact point the point of its tile
nearest to ``anchor + follow_distance * d`` (``anchor`` = the target keypoint, else the
function or grasp keypoint). When both waypoints share a tile there is no horizontal motion and
both sit over the anchor (inside their tile). A tile is read on the horizontal plane through the
anchor (its pixel's ray meets that plane), not on whatever surface the tile shows: the region
behind an open laptop lid is the table, 20 cm below the lid's edge, and reading the tile there
would put the waypoint far behind the lid. Heights: ``same`` is the anchor's height, ``above``
that plus ``above_offset``.

Without a target keypoint the held object (or the fingertip) is moved from where it is, as in
pulling a plug out of its port: the pre-contact point is then sought at the anchor itself, not
``approach_distance`` before it (which would first push the plug back into the port).

Putting an object down (``target_angle`` ``downward`` with the grasp keypoint as the function
keypoint) moves the object itself onto the target, and what must arrive there is the object's
bottom, not the marked point on its top: the function point is then lowered to the surface the
object stands on (the median height of a ring of pixels around its mask) under the centre of
its mask, so the object arrives centred on the target whatever part of it was grasped; the
target is raised by ``place_clearance`` so the object is let go just above the surface it is
put on. When both the object and the target's object are elongated (the long side of their
masks at least ``elongation`` times the short one, e.g. glasses and their case), the object
turns on its way so that its long axis lies along the container's (the smaller of the two
turns that do): glasses put down across a case 10 cm wide end on its wall.

Inserting a part of the held object (``downward`` with a function keypoint of its own on the
grasped object, e.g. the stem end of roses standing in a holder) moves that part, the object's
lower end, into the target. The top camera cannot see a lower end (it is under the object or
in its holder) and the mark nearest it lies higher up the object, on whatever surface shows
there; a function point lifted there ends up to 10 cm too high, and the part is then driven
into the bottom of the target. Its height is taken as that of the surface the object stands on
(the same ring around its mask), its position from the mark; the target is raised by
``place_clearance`` as for putting down.

Sweeping with a held tool (a horizontal ``target_angle``, a function keypoint of its own on the
grasped object, a target keypoint, both waypoints at the ``same`` height) slides the tool's
working part along the surface the swept things lie on. Both keypoints are seen from above: the
function mark on the tool's top (the top of a 4.4 cm roller, of a 4 cm broom head), the target
mark on the top of what is swept. The tool is then driven its own height into the surface (the
arm stalls, or the tool is squeezed out of the hand). Both heights are taken from the rings
around the masks instead: the function point at the surface the tool lay on (its underside),
the target at the surface the swept things lie on.

This is MOKA's tile semantics made deterministic: a tile is a region, and the point taken in it
is the one that best continues the motion through the target (``waypoint_mode = "nearest"``);
``"sample"`` draws a pixel uniformly in the tile as the paper describes, ``"centre"`` takes the
tile's centre.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from moka_rt import msgs
from moka_rt.motion.affordance import Affordance3D
from moka_rt.perception.errors import LiftingError
from moka_rt.perception.grid import TileGrid
from moka_rt.perception.lifting import deproject, project

WaypointMode = Literal["nearest", "sample", "centre"]


@dataclass(frozen=True)
class LiftingConfig:
    """How replies become 3D points (metres)."""

    above_offset: float = 0.12
    """Height of an ``above`` waypoint over the anchor."""
    approach_distance: float = 0.08
    """How far before the anchor the pre-contact point is sought, along the motion."""
    follow_distance: float = 0.12
    """How far past the anchor the post-contact point is sought, along the motion."""
    waypoint_mode: WaypointMode = "nearest"
    place_clearance: float = 0.012
    """When putting an object down: its bottom stops this far above the target surface."""
    align_axes: bool = True
    """Putting down: line an elongated object's long axis up with an elongated target's."""
    elongation: float = 1.4
    """The long/short side ratio above which a mask's long axis is lined up."""
    support_ring_px: int = 6
    """Width of the ring around an object's mask whose height is the surface it stands on."""


@dataclass(frozen=True)
class DepthFrame:
    """What lifting needs of a camera frame."""

    depth: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray

    @classmethod
    def from_msg(cls, frame: msgs.CameraFrame) -> DepthFrame:
        return cls(
            frame.depth.to_numpy(),
            np.asarray(frame.intrinsics, float),
            np.asarray(frame.extrinsics, float),
        )


def _mark(markset: msgs.MarkSet, label: str) -> msgs.Mark:
    for mark in markset.marks:
        if mark.label == label:
            return mark
    raise LiftingError(
        f"label {label!r} was not drawn; drawn: {', '.join(m.label for m in markset.marks)}"
    )


def lift_keypoint(
    label: str, markset: msgs.MarkSet, masks: Mapping[str, np.ndarray], frame: DepthFrame
) -> np.ndarray:
    """The world point of a drawn mark, with depth taken on its object's mask."""
    mark = _mark(markset, label)
    return deproject(
        (mark.x, mark.y),
        frame.depth,
        frame.intrinsics,
        frame.extrinsics,
        mask=masks.get(mark.object),
    )


def _tile_point(
    grid: TileGrid,
    tile: str,
    wanted: np.ndarray,
    frame: DepthFrame,
    mode: WaypointMode,
    rng: np.random.Generator,
) -> np.ndarray:
    """A point inside ``tile`` on the horizontal plane at ``wanted``'s height: the one nearest
    ``wanted`` (world), a random one or the centre one."""
    x0, y0, x1, y1 = grid.box(tile)
    if mode == "sample":
        pixel = grid.sample_pixel(tile, rng)
    elif mode == "centre":
        pixel = ((x0 + x1 - 1) // 2, (y0 + y1 - 1) // 2)
    else:
        u, v = project(wanted, frame.intrinsics, frame.extrinsics)
        if x0 <= u < x1 and y0 <= v < y1:
            return np.asarray(wanted, dtype=float).copy()
        pixel = (int(np.clip(round(u), x0, x1 - 1)), int(np.clip(round(v), y0, y1 - 1)))
    return _ray_at_height(pixel, float(wanted[2]), frame)


def _ray_at_height(pixel: tuple[float, float], z: float, frame: DepthFrame) -> np.ndarray:
    """Where the camera ray through ``pixel`` meets the horizontal plane at height ``z``."""
    K, T = frame.intrinsics, frame.extrinsics
    ray = T[:3, :3] @ np.array([(pixel[0] - K[0, 2]) / K[0, 0], (pixel[1] - K[1, 2]) / K[1, 1], 1])
    origin = T[:3, 3]
    if abs(ray[2]) < 1e-9:
        raise LiftingError(f"the ray through pixel {pixel} never reaches height {z:.3f} m")
    return origin + (z - origin[2]) / ray[2] * ray


def _tile_centre_world(grid: TileGrid, tile: str, frame: DepthFrame) -> np.ndarray:
    x0, y0, x1, y1 = grid.box(tile)
    in_tile = np.zeros(frame.depth.shape[:2], dtype=bool)
    in_tile[y0:y1, x0:x1] = True
    centre = ((x0 + x1 - 1) // 2, (y0 + y1 - 1) // 2)
    return deproject(centre, frame.depth, frame.intrinsics, frame.extrinsics, mask=in_tile)


def _mask_centre_xy(mask: np.ndarray, frame: DepthFrame) -> np.ndarray:
    """World xy of the centroid of ``mask``'s pixels, lifted with their own depth."""
    rows, cols = np.nonzero(mask & np.isfinite(frame.depth) & (frame.depth > 0))
    return _world_points(rows, cols, frame)[:, :2].mean(axis=0)


def _world_points(rows: np.ndarray, cols: np.ndarray, frame: DepthFrame) -> np.ndarray:
    K, T = frame.intrinsics, frame.extrinsics
    z = frame.depth[rows, cols]
    camera = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
    return camera @ T[:3, :3].T + T[:3, 3]


def long_axis(mask: np.ndarray, frame: DepthFrame, elongation: float) -> float | None:
    """World yaw (rad, in [0, pi)) of the long axis of ``mask``'s lifted pixels; ``None`` when
    the mask is not elongated (long/short standard deviation below ``elongation``)."""
    rows, cols = np.nonzero(mask & np.isfinite(frame.depth) & (frame.depth > 0))
    if len(rows) < 10:
        return None
    xy = _world_points(rows, cols, frame)[:, :2]
    values, vectors = np.linalg.eigh(np.cov(xy.T))
    if values[0] <= 0 or np.sqrt(values[1] / values[0]) < elongation:
        return None
    major = vectors[:, 1]
    return float(np.arctan2(major[1], major[0]) % np.pi)


def _alignment_turn(
    held: np.ndarray, container: np.ndarray, frame: DepthFrame, elongation: float
) -> float:
    """The turn (rad, in [-pi/2, pi/2)) that lines the held object's long axis up with the
    container's; 0 when either is not elongated."""
    a = long_axis(held, frame, elongation)
    b = long_axis(container, frame, elongation)
    if a is None or b is None:
        return 0.0
    return float((b - a + np.pi / 2) % np.pi - np.pi / 2)


def support_height(mask: np.ndarray, frame: DepthFrame, ring_px: int) -> float | None:
    """World height of the surface around ``mask`` (the median of a ``ring_px`` wide ring),
    ``None`` when the ring has no valid depth."""
    import cv2

    inside = mask.astype(np.uint8)
    kernel = np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)
    ring = (cv2.dilate(inside, kernel) > 0) & (inside == 0)
    rows, cols = np.nonzero(ring & np.isfinite(frame.depth) & (frame.depth > 0))
    if len(rows) == 0 or not np.any(mask):
        return None
    return float(np.median(_world_points(rows, cols, frame)[:, 2]))


def _putting_down(reply: msgs.MotionReply) -> bool:
    return bool(
        reply.target_angle == "downward"
        and reply.grasp_keypoint
        and reply.target_keypoint
        and reply.function_keypoint == reply.grasp_keypoint
    )


HORIZONTAL_ANGLES = frozenset({"forward", "backward", "left", "right"})


def _tool_on(reply: msgs.MotionReply, markset: msgs.MarkSet) -> bool:
    """Whether the reply's function keypoint is a point of its own on the grasped object."""
    if not (
        reply.grasp_keypoint
        and reply.function_keypoint
        and reply.function_keypoint != reply.grasp_keypoint
    ):
        return False
    grasped = _mark(markset, reply.grasp_keypoint).object
    return _mark(markset, reply.function_keypoint).object == grasped


def _sweeping(reply: msgs.MotionReply, markset: msgs.MarkSet) -> bool:
    return bool(
        reply.target_angle in HORIZONTAL_ANGLES
        and reply.target_keypoint
        and reply.pre_contact_tile
        and reply.post_contact_tile
        and reply.pre_contact_height == "same"
        and reply.post_contact_height == "same"
        and _tool_on(reply, markset)
    )


def _inserting(reply: msgs.MotionReply, markset: msgs.MarkSet) -> bool:
    return bool(
        reply.target_angle == "downward" and reply.target_keypoint and _tool_on(reply, markset)
    )


def lift_affordance(
    reply: msgs.MotionReply,
    markset: msgs.MarkSet,
    masks: Mapping[str, np.ndarray],
    frame: DepthFrame,
    *,
    config: LiftingConfig | None = None,
    rng: np.random.Generator | None = None,
    release: bool = True,
) -> Affordance3D:
    """The 3D affordance of ``reply`` (validated against ``markset``)."""
    cfg = config or LiftingConfig()
    rng = rng or np.random.default_rng(0)
    grid = TileGrid(markset.width, markset.height, rows=markset.grid_rows, cols=markset.grid_cols)

    def point(label: str) -> np.ndarray | None:
        return lift_keypoint(label, markset, masks, frame) if label else None

    grasp = point(reply.grasp_keypoint)
    function = point(reply.function_keypoint)
    target = point(reply.target_keypoint)
    place_turn = 0.0
    if _putting_down(reply) and function is not None and target is not None:
        grasped = _mark(markset, reply.grasp_keypoint).object
        mask = masks.get(grasped)
        bottom = None if mask is None else support_height(mask, frame, cfg.support_ring_px)
        if bottom is not None:
            function = np.array([*_mask_centre_xy(mask.astype(bool), frame), bottom])
            target = target + np.array([0.0, 0.0, cfg.place_clearance])
        container = masks.get(_mark(markset, reply.target_keypoint).object)
        if cfg.align_axes and mask is not None and container is not None:
            place_turn = _alignment_turn(
                mask.astype(bool), container.astype(bool), frame, cfg.elongation
            )
    elif _inserting(reply, markset) and function is not None and target is not None:
        mask = masks.get(_mark(markset, reply.grasp_keypoint).object)
        bottom = None if mask is None else support_height(mask, frame, cfg.support_ring_px)
        if bottom is not None:
            function = np.array([function[0], function[1], bottom])
            target = target + np.array([0.0, 0.0, cfg.place_clearance])
    elif _sweeping(reply, markset) and function is not None and target is not None:
        tool = masks.get(_mark(markset, reply.grasp_keypoint).object)
        swept = masks.get(_mark(markset, reply.target_keypoint).object)
        underside = None if tool is None else support_height(tool, frame, cfg.support_ring_px)
        surface = None if swept is None else support_height(swept, frame, cfg.support_ring_px)
        if underside is not None and surface is not None:
            function = np.array([function[0], function[1], underside])
            target = np.array([target[0], target[1], surface])
    anchor = next((p for p in (target, function, grasp) if p is not None), None)
    pre = post = None
    if reply.pre_contact_tile or reply.post_contact_tile:
        if anchor is None:
            tile = reply.pre_contact_tile or reply.post_contact_tile
            anchor = _tile_centre_world(grid, tile, frame)
        direction = np.zeros(3)
        if (
            reply.pre_contact_tile
            and reply.post_contact_tile
            and reply.pre_contact_tile != reply.post_contact_tile
        ):
            delta = _tile_centre_world(grid, reply.post_contact_tile, frame) - _tile_centre_world(
                grid, reply.pre_contact_tile, frame
            )
            delta[2] = 0.0
            if np.linalg.norm(delta) > 1e-6:
                direction = delta / np.linalg.norm(delta)

        def waypoint(tile: str, offset: float, height: str) -> np.ndarray | None:
            if not tile:
                return None
            wanted = anchor + offset * direction
            xyz = _tile_point(grid, tile, wanted, frame, cfg.waypoint_mode, rng)
            xyz[2] = anchor[2] + (cfg.above_offset if height == "above" else 0.0)
            return xyz

        approach = cfg.approach_distance if target is not None else 0.0
        pre = waypoint(reply.pre_contact_tile, -approach, reply.pre_contact_height)
        post = waypoint(reply.post_contact_tile, cfg.follow_distance, reply.post_contact_height)
    return Affordance3D(
        grasp=grasp,
        function=function,
        target=target,
        pre_contact=pre,
        post_contact=post,
        target_angle=reply.target_angle,
        release=release,
        place_turn=place_turn,
    )
