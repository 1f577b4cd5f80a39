"""One subtask's marks: keypoints proposed on the segmented objects, drawn over the waypoint
grid (DESIGN.md section 1, steps 3 and 4)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from moka_rt import msgs
from moka_rt.perception.errors import MarkError
from moka_rt.perception.grid import TileGrid
from moka_rt.perception.keypoints import propose_keypoints
from moka_rt.perception.marks import draw_marks, draw_object_marks
from moka_rt.perception.png import encode_png


@dataclass(frozen=True)
class AnnotatedImage:
    """The annotated image (RGB and its lossless PNG) and what was drawn on it."""

    rgb: np.ndarray
    png: bytes
    markset: msgs.MarkSet
    boxes: dict[str, tuple[int, int, int, int]]
    """Each object's mask box (x0, y0, x1, y1), ends exclusive."""


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """The box ``(x0, y0, x1, y1)`` (ends exclusive) of a mask's nonzero pixels; raises
    :class:`MarkError` for an empty mask."""
    x, y, w, h = cv2.boundingRect((mask != 0).view(np.uint8))
    if w == 0:
        raise MarkError(f"an empty {mask.shape[1]}x{mask.shape[0]} mask has no box")
    return x, y, x + w, y + h


def annotate_subtask(
    rgb: np.ndarray,
    masks: Mapping[str, np.ndarray],
    object_grasped: str,
    object_unattached: str,
    *,
    grid_rows: int = 5,
    grid_cols: int = 5,
    num_boundary: int = 5,
    min_area: int = 50,
    depth: np.ndarray | None = None,
) -> AnnotatedImage:
    """Propose keypoints on the grasped (red ``P``) and unattached (blue ``Q``) objects' masks
    and draw them with the grid; with the frame's ``depth`` an open container's centre mark
    goes on its floor (:func:`propose_keypoints`). Raises :class:`MaskTooSmallError` for a mask
    too small to mark.
    """
    height, width = rgb.shape[:2]
    grid = TileGrid(width, height, rows=grid_rows, cols=grid_cols)
    grasped = unattached = None
    if object_grasped:
        points = propose_keypoints(masks[object_grasped], num_boundary, min_area=min_area)
        grasped = (object_grasped, points)
    if object_unattached:
        points = propose_keypoints(
            masks[object_unattached], num_boundary, min_area=min_area, depth=depth
        )
        unattached = (object_unattached, points)
    annotated, markset = draw_marks(rgb, grasped, unattached, grid)
    boxes = {name: mask_box(masks[name]) for name in (object_grasped, object_unattached) if name}
    return AnnotatedImage(annotated, encode_png(annotated), markset, boxes)


def annotate_objects(
    rgb: np.ndarray,
    masks: Mapping[str, np.ndarray],
    names: Sequence[str],
    *,
    grid_rows: int = 5,
    grid_cols: int = 5,
    num_boundary: int = 5,
    min_area: int = 50,
) -> AnnotatedImage:
    """Every named object's keypoints, labelled ``P``, ``Q``, ``R``, ... in the order of
    ``names``, with the grid: the image of the no-hierarchy single query."""
    height, width = rgb.shape[:2]
    grid = TileGrid(width, height, rows=grid_rows, cols=grid_cols)
    objects = [
        (name, propose_keypoints(masks[name], num_boundary, min_area=min_area)) for name in names
    ]
    annotated, markset = draw_object_marks(rgb, objects, grid)
    boxes = {name: mask_box(masks[name]) for name in names}
    return AnnotatedImage(annotated, encode_png(annotated), markset, boxes)
