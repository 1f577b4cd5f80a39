"""Judge a motion reply against the simulator's ground truth before executing it.

In simulation a reply counts as a reasoning failure when its chosen points miss the
ground-truth parts: a keypoint lifted farther than ``keypoint_tolerance`` (horizontally) from
its ground-truth point, a keypoint given where the truth has none or missing where it has one,
or a waypoint tile more than ``tile_tolerance`` tiles away from the tile that holds the
ground-truth waypoint. A ground-truth target that is a free point (nothing unattached was
marked, e.g. "lift the tool") cannot be named by a keypoint: its absence is no mistake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from moka_rt import msgs
from moka_rt.motion.affordance import Affordance3D
from moka_rt.perception.grid import TileGrid
from moka_rt.perception.lifting import project
from moka_rt.reasoning.validation import object_key
from moka_rt.sim.tasks.base import GroundTruthAffordance


@dataclass(frozen=True)
class JudgeConfig:
    keypoint_tolerance: float = 0.05
    """Metres, horizontal."""
    tile_tolerance: int = 1
    """Tiles (Chebyshev distance on the grid)."""


def _tile_distance(grid: TileGrid, a: str, b: str) -> int:
    ax0, ay0, _, _ = grid.box(a)
    bx0, by0, _, _ = grid.box(b)
    col = abs(ax0 - bx0) / (grid.width / grid.cols)
    row = abs(ay0 - by0) / (grid.height / grid.rows)
    return round(max(col, row))


def _has_unattached_marks(markset: msgs.MarkSet, unattached: str | None) -> bool:
    """Whether the unattached object was marked: marks on ``unattached`` when it is named
    (every object's marks share one image without the hierarchy), else any blue ``Q`` mark."""
    if unattached is not None:
        wanted = object_key(unattached)
        return bool(wanted) and any(object_key(mark.object) == wanted for mark in markset.marks)
    return any(mark.label.startswith("Q") for mark in markset.marks)


def _in_region(point: np.ndarray, region: tuple[float, ...]) -> bool:
    """Whether ``point`` lies over the rectangle ``(x, y, yaw, half_x, half_y)`` (none: no)."""
    if len(region) != 5:
        return False
    x, y, yaw, half_x, half_y = region
    dx, dy = float(point[0]) - x, float(point[1]) - y
    c, s = np.cos(yaw), np.sin(yaw)
    return abs(c * dx + s * dy) <= half_x and abs(-s * dx + c * dy) <= half_y


def judge_reply(
    reply: msgs.MotionReply,
    lifted: Affordance3D,
    truth: GroundTruthAffordance,
    markset: msgs.MarkSet,
    intrinsics: np.ndarray,
    extrinsics: np.ndarray,
    config: JudgeConfig | None = None,
    unattached: str | None = None,
) -> list[str]:
    """What is wrong with the reply, in words; empty when it matches the ground truth.

    A function keypoint is only judged when the ground truth's function point is a distinct
    part (not the grasp point itself). ``unattached`` names the subtask's unattached object
    (None: the object whose marks are the blue ``Q`` ones)."""
    cfg = config or JudgeConfig()
    problems: list[str] = []
    for name, label in (
        ("grasp", reply.grasp_keypoint),
        ("target", reply.target_keypoint),
        ("function", reply.function_keypoint),
    ):
        chosen = getattr(lifted, name)
        expected = getattr(truth, name)
        if name == "function" and (
            expected is None or truth.grasp is None or np.linalg.norm(expected - truth.grasp) < 0.02
        ):
            continue
        if expected is None:
            continue
        if chosen is None and name == "target" and not _has_unattached_marks(markset, unattached):
            continue
        if chosen is None:
            problems.append(
                f"{name} keypoint missing; the {truth.parts.get(name, name)} was expected"
            )
            continue
        if name == "target" and _in_region(chosen, truth.target_region):
            continue
        miss = float(np.linalg.norm((chosen - expected)[:2]))
        if miss > cfg.keypoint_tolerance:
            problems.append(
                f"{name} keypoint {label} is {miss * 100:.0f} cm from the "
                f"{truth.parts.get(name, name)} (tolerance "
                f"{cfg.keypoint_tolerance * 100:.0f} cm)"
            )
    grid = TileGrid(markset.width, markset.height, rows=markset.grid_rows, cols=markset.grid_cols)
    for name, tile in (
        ("pre_contact", reply.pre_contact_tile),
        ("post_contact", reply.post_contact_tile),
    ):
        expected = getattr(truth, name)
        if expected is None or not tile:
            continue
        u, v = project(expected, intrinsics, extrinsics)
        u = float(np.clip(u, 0, markset.width - 1))
        v = float(np.clip(v, 0, markset.height - 1))
        want = grid.tile_at(int(u), int(v))
        off = _tile_distance(grid, tile, want)
        if off > cfg.tile_tolerance:
            problems.append(
                f"{name} tile {tile} is {off} tiles from {want}, where the "
                "ground-truth waypoint lies"
            )
    return problems
