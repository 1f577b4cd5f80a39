"""Marks drawn on the camera image for the low-level VLM query (DESIGN.md section 1 steps 3-4).

Candidate keypoints on the grasped object are red dots ``P1..Pn``, those on the unattached object
blue dots ``Q1..Qn``; the waypoint grid and its tile names lie underneath. The no-hierarchy
ablation marks every object at once (:func:`draw_object_marks`): ``P``, ``Q``, ``R``, ... one
letter and colour per object. Each label is placed
by trying offsets around its dot (eight directions, growing distances) and keeping the one that
collides least with the labels already placed, the dots and the tile names, inside the image; a
label pushed away from its dot gets a thin leader line. :func:`layout_marks` computes the layout
alone, :func:`draw_marks` draws it and returns the :class:`msgs.MarkSet` that travels with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from moka_rt import msgs
from moka_rt.perception.drawing import (
    WHITE,
    Box,
    Color,
    Style,
    draw_grid,
    halo_color,
    paste_sprite,
    text_sprite,
    tile_label_boxes,
)
from moka_rt.perception.errors import MarkError
from moka_rt.perception.grid import TileGrid

GRASPED_COLOR: Color = (255, 0, 0)
UNATTACHED_COLOR: Color = (0, 0, 255)
OBJECT_PREFIXES = "PQRSTUVWXYZABCDEFGHJKLMNO"
"""Label letters of the objects marked together, in order (no ``I``: it reads as a 1)."""
OBJECT_COLORS: tuple[Color, ...] = (
    GRASPED_COLOR,
    UNATTACHED_COLOR,
    (0, 150, 0),
    (200, 0, 200),
    (230, 120, 0),
    (0, 150, 170),
    (120, 60, 0),
    (90, 0, 160),
)

ObjectPoints = tuple[str, np.ndarray]
"""An object's name and its keypoints, ``(n, 2)`` integer ``(x, y)`` pixels."""

# Costs per overlapping pixel: label on label is what must not happen, a label on a dot hides
# a candidate, a label on a tile name only hurts readability.
_LABEL_COST, _DOT_COST, _TILE_COST = 1000.0, 20.0, 1.0
_RINGS = 16
_DIAGONAL = 0.7071
_DIRECTIONS = ((1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1))
# Candidate label positions, nearest ring first, each ring in _DIRECTIONS order.
_RING_INDEX = np.repeat(np.arange(_RINGS), len(_DIRECTIONS))
_DX = np.tile(np.array([d[0] for d in _DIRECTIONS]), _RINGS)
_DY = np.tile(np.array([d[1] for d in _DIRECTIONS]), _RINGS)


@dataclass(frozen=True)
class PlacedMark:
    """One mark with where its label went."""

    mark: msgs.Mark
    color: Color
    label_box: Box
    leader: bool
    """True when the label sits away from its dot and a leader line joins them."""


@dataclass(frozen=True)
class MarkLayout:
    """Every mark of an image and its label placement."""

    width: int
    height: int
    placed: tuple[PlacedMark, ...]
    style: Style

    def markset(self, grid: TileGrid) -> msgs.MarkSet:
        """The wire metadata of this layout drawn over ``grid``."""
        return msgs.MarkSet(
            width=self.width,
            height=self.height,
            marks=[placed.mark for placed in self.placed],
            grid_rows=grid.rows,
            grid_cols=grid.cols,
            tiles=grid.tiles(),
        )


def layout_marks(
    grid: TileGrid,
    grasped: ObjectPoints | None,
    unattached: ObjectPoints | None,
    *,
    style: Style | None = None,
) -> MarkLayout:
    """Labels and label positions for the keypoints of both objects on ``grid``'s image."""
    entries = [
        (prefix, color, entry)
        for prefix, color, entry in (
            ("P", GRASPED_COLOR, grasped),
            ("Q", UNATTACHED_COLOR, unattached),
        )
        if entry is not None
    ]
    return _layout(grid, entries, style)


def layout_object_marks(
    grid: TileGrid, objects: Sequence[ObjectPoints], *, style: Style | None = None
) -> MarkLayout:
    """Labels and label positions for the keypoints of every object in ``objects``, the n-th
    object's labelled with the n-th letter of :data:`OBJECT_PREFIXES`."""
    if len(objects) > len(OBJECT_PREFIXES):
        raise MarkError(
            f"{len(objects)} objects to mark, at most {len(OBJECT_PREFIXES)} fit one image"
        )
    entries = [
        (OBJECT_PREFIXES[i], OBJECT_COLORS[i % len(OBJECT_COLORS)], entry)
        for i, entry in enumerate(objects)
    ]
    return _layout(grid, entries, style)


def _layout(
    grid: TileGrid,
    entries: Sequence[tuple[str, Color, ObjectPoints]],
    style: Style | None,
) -> MarkLayout:
    style = style or Style.for_image(grid.width, grid.height)
    marks: list[tuple[msgs.Mark, Color]] = []
    for prefix, color, (name, points) in entries:
        for i, (x, y) in enumerate(_checked_points(points, grid, name), start=1):
            marks.append((msgs.Mark(f"{prefix}{i}", x, y, name), color))
    dot = style.dot_radius + 1
    dots = np.array(
        [(m.x - dot, m.y - dot, m.x + dot + 1, m.y + dot + 1) for m, _ in marks], dtype=np.int64
    ).reshape(-1, 4)
    tiles = np.array(list(tile_label_boxes(grid, style).values()), dtype=np.int64).reshape(-1, 4)
    labels = np.zeros((0, 4), dtype=np.int64)
    placed = []
    for mark, color in marks:
        size = text_sprite(mark.label, style.label_scale, style.label_thickness, style.halo).size
        box, ring = _place_label(mark, size, style, grid, labels, dots, tiles)
        labels = np.vstack([labels, np.array(box)[None]])
        placed.append(PlacedMark(mark, color, box, leader=ring > 0))
    return MarkLayout(grid.width, grid.height, tuple(placed), style)


def draw_marks(
    rgb: np.ndarray,
    grasped: ObjectPoints | None,
    unattached: ObjectPoints | None,
    grid: TileGrid,
    *,
    style: Style | None = None,
) -> tuple[np.ndarray, msgs.MarkSet]:
    """The annotated copy of ``rgb`` (grid, tile names, dots, labels) and its metadata."""
    _check_image(rgb, grid)
    layout = layout_marks(grid, grasped, unattached, style=style)
    return render_layout(rgb, layout, grid), layout.markset(grid)


def draw_object_marks(
    rgb: np.ndarray,
    objects: Sequence[ObjectPoints],
    grid: TileGrid,
    *,
    style: Style | None = None,
) -> tuple[np.ndarray, msgs.MarkSet]:
    """The annotated copy of ``rgb`` with every object's marks (:func:`layout_object_marks`)."""
    _check_image(rgb, grid)
    layout = layout_object_marks(grid, objects, style=style)
    return render_layout(rgb, layout, grid), layout.markset(grid)


def _check_image(rgb: np.ndarray, grid: TileGrid) -> None:
    if rgb.shape != (grid.height, grid.width, 3) or rgb.dtype != np.uint8:
        raise MarkError(
            f"image must be {grid.height}x{grid.width}x3 uint8 to match the grid, "
            f"got {rgb.shape} {rgb.dtype}"
        )


def render_layout(rgb: np.ndarray, layout: MarkLayout, grid: TileGrid) -> np.ndarray:
    """Draw ``layout`` and ``grid`` on a copy of ``rgb``."""
    style = layout.style
    image = np.ascontiguousarray(rgb, dtype=np.uint8).copy()
    draw_grid(image, grid, style)
    for placed in layout.placed:
        if placed.leader:
            end = _nearest_point_of_box(placed.label_box, placed.mark.x, placed.mark.y)
            cv2.line(image, (placed.mark.x, placed.mark.y), end, WHITE, 3, cv2.LINE_AA)
            cv2.line(image, (placed.mark.x, placed.mark.y), end, placed.color, 1, cv2.LINE_AA)
    border = max(1, style.dot_radius // 3)
    for placed in layout.placed:
        centre = (placed.mark.x, placed.mark.y)
        cv2.circle(image, centre, style.dot_radius + border, WHITE, -1, cv2.LINE_AA)
        cv2.circle(image, centre, style.dot_radius, placed.color, -1, cv2.LINE_AA)
    for placed in layout.placed:
        sprite = text_sprite(
            placed.mark.label, style.label_scale, style.label_thickness, style.halo
        )
        x0, y0, _, _ = placed.label_box
        paste_sprite(image, sprite, x0, y0, placed.color, halo_color(placed.color))
    return image


def _checked_points(points: np.ndarray, grid: TileGrid, name: str) -> list[tuple[int, int]]:
    array = np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 2:
        raise MarkError(f"keypoints of {name!r} must be (n, 2) (x, y), got shape {array.shape}")
    result = []
    for x, y in array.astype(np.int64).tolist():
        if not (0 <= x < grid.width and 0 <= y < grid.height):
            raise MarkError(
                f"keypoint ({x}, {y}) of {name!r} is outside the {grid.width}x{grid.height} image"
            )
        result.append((x, y))
    return result


def _place_label(
    mark: msgs.Mark,
    size: tuple[int, int],
    style: Style,
    grid: TileGrid,
    labels: np.ndarray,
    dots: np.ndarray,
    tiles: np.ndarray,
) -> tuple[Box, int]:
    """The least-colliding label box around ``mark`` and the ring (0 = next to the dot) it is on."""
    w, h = size
    reach = style.dot_radius + style.label_gap + _RING_INDEX * max(h, 4)
    reach = reach * np.where(_DX * _DY != 0, _DIAGONAL, 1.0)
    x0 = np.where(_DX > 0, mark.x + reach, np.where(_DX < 0, mark.x - reach - w, mark.x - w / 2))
    y0 = np.where(_DY > 0, mark.y + reach, np.where(_DY < 0, mark.y - reach - h, mark.y - h / 2))
    corners = np.rint(np.stack([x0, y0], axis=1)).astype(np.int64)
    # Shift every candidate inside the image.
    np.clip(corners, 0, [max(grid.width - w, 0), max(grid.height - h, 0)], out=corners)
    candidates = np.hstack([corners, corners + np.array([w, h])])
    cost = _overlap_cost(candidates, labels, dots, tiles) + 0.01 * np.arange(len(candidates))
    best = int(np.argmin(cost))
    x0, y0, x1, y1 = (int(v) for v in candidates[best])
    return (x0, y0, x1, y1), int(_RING_INDEX[best])


def _overlap_cost(
    candidates: np.ndarray, labels: np.ndarray, dots: np.ndarray, tiles: np.ndarray
) -> np.ndarray:
    """Weighted overlap area of each candidate box with the labels, dots and tile names."""
    obstacles = np.concatenate([labels, dots, tiles]).reshape(-1, 4)
    weights = np.repeat([_LABEL_COST, _DOT_COST, _TILE_COST], [len(labels), len(dots), len(tiles)])
    a, b = candidates[:, None, :], obstacles[None, :, :]
    ix = np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0])
    iy = np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1])
    return (np.maximum(ix, 0) * np.maximum(iy, 0)) @ weights


def _nearest_point_of_box(box: Box, x: int, y: int) -> tuple[int, int]:
    x0, y0, x1, y1 = box
    return min(max(x, x0), x1 - 1), min(max(y, y0), y1 - 1)
