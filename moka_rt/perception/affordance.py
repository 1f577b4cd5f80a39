"""The affordance picture of the episode report: which marks the reasoning chose and the motion
it implies (DESIGN.md section 1 steps 5 and 8).

On top of the camera image (raw or already annotated): the grasp, function and target points
ringed and named, the chosen pre- and post-contact tiles shaded, and the function point's path
pre-contact -> target -> post-contact as arrows, with a caption of the reply.
"""

from __future__ import annotations

from collections.abc import Mapping
from itertools import pairwise

import cv2
import numpy as np

from moka_rt import msgs
from moka_rt.perception.drawing import WHITE, Color, Style, draw_text, text_sprite
from moka_rt.perception.errors import MarkError, TileNameError

GRASP_COLOR: Color = (0, 200, 0)
FUNCTION_COLOR: Color = (255, 140, 0)
TARGET_COLOR: Color = (220, 0, 220)
PRE_TILE_COLOR: Color = (255, 230, 0)
POST_TILE_COLOR: Color = (0, 220, 255)
PATH_COLOR: Color = (255, 255, 0)

Pixel = tuple[float, float]


def draw_affordance(
    rgb: np.ndarray,
    markset: msgs.MarkSet,
    reply: msgs.MotionReply,
    *,
    waypoint_pixels: Mapping[str, Pixel] | None = None,
    caption: str = "",
) -> np.ndarray:
    """A copy of ``rgb`` showing ``reply`` over the marks of ``markset``.

    ``waypoint_pixels`` may give where the waypoints were actually sampled (keys
    ``"pre_contact"``, ``"post_contact"``, e.g. projections of the lifted points); tile centres
    are used otherwise. ``caption`` (e.g. the subtask) goes above the reply's summary.
    """
    if rgb.shape[:2] != (markset.height, markset.width):
        raise MarkError(
            f"image is {rgb.shape[1]}x{rgb.shape[0]}, the marks were drawn on "
            f"{markset.width}x{markset.height}"
        )
    style = Style.for_image(markset.width, markset.height)
    image = np.ascontiguousarray(rgb, dtype=np.uint8).copy()
    points = {
        role: _mark_pixel(markset, label)
        for role, label in (
            ("grasp", reply.grasp_keypoint),
            ("function", reply.function_keypoint),
            ("target", reply.target_keypoint),
        )
        if label
    }
    given = dict(waypoint_pixels or {})
    waypoints = {}
    for key, tile, color in (
        ("pre_contact", reply.pre_contact_tile, PRE_TILE_COLOR),
        ("post_contact", reply.post_contact_tile, POST_TILE_COLOR),
    ):
        if tile:
            box = _tile_box(markset, tile)
            _shade(image, box, color)
            text = key.replace("_", "-")
            h = text_sprite(text, style.label_scale, 1, style.halo).size[1]
            draw_text(
                image, text, box[0] + 3, box[3] - h - 3, style.label_scale, 1, style.halo, color
            )
            waypoints[key] = given.get(key, ((box[0] + box[2] - 1) / 2, (box[1] + box[3] - 1) / 2))
    path = [
        p
        for p in (
            waypoints.get("pre_contact", points.get("function")),
            points.get("target"),
            waypoints.get("post_contact"),
        )
        if p is not None
    ]
    thickness = max(2, style.dot_radius // 2)
    for start, end in pairwise(path):
        _arrow(image, start, end, thickness, style)
    roles = (("grasp", GRASP_COLOR), ("function", FUNCTION_COLOR), ("target", TARGET_COLOR))
    for order, (role, color) in enumerate(roles):
        if role in points:
            text = f"{role} {getattr(reply, role + '_keypoint')}"
            _ring(image, points[role], order, text, color, style)
    _caption(image, caption, reply, style)
    return image


def _mark_pixel(markset: msgs.MarkSet, label: str) -> Pixel:
    for mark in markset.marks:
        if mark.label == label:
            return float(mark.x), float(mark.y)
    drawn = ", ".join(mark.label for mark in markset.marks) or "none"
    raise MarkError(f"no mark {label!r} was drawn; marks drawn: {drawn}")


def _tile_box(markset: msgs.MarkSet, name: str) -> tuple[int, int, int, int]:
    for tile in markset.tiles:
        if tile.name == name:
            return tile.x0, tile.y0, tile.x1, tile.y1
    names = [tile.name for tile in markset.tiles]
    span = f"{names[0]}..{names[-1]}" if names else "none"
    raise TileNameError(f"no tile {name!r} in the marks' grid; tiles: {span}")


def _shade(image: np.ndarray, box: tuple[int, int, int, int], color: Color) -> None:
    x0, y0, x1, y1 = box
    region = image[y0:y1, x0:x1]
    region[:] = (0.7 * region + 0.3 * np.array(color)).astype(np.uint8)
    cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), color, 2)


def _arrow(image: np.ndarray, start: Pixel, end: Pixel, thickness: int, style: Style) -> None:
    a = (round(start[0]), round(start[1]))
    b = (round(end[0]), round(end[1]))
    length = max(float(np.hypot(b[0] - a[0], b[1] - a[1])), 1.0)
    tip = min(0.4, 4.0 * style.dot_radius / length)
    cv2.arrowedLine(image, a, b, (0, 0, 0), thickness + 2, cv2.LINE_AA, tipLength=tip)
    cv2.arrowedLine(image, a, b, PATH_COLOR, thickness, cv2.LINE_AA, tipLength=tip)


def _ring(
    image: np.ndarray, point: Pixel, order: int, text: str, color: Color, style: Style
) -> None:
    """A ring around a chosen point and its role; ``order`` (0, 1, 2) gives each role its own
    radius and label line, so roles sharing one point (grasp = function) stay readable."""
    centre = (round(point[0]), round(point[1]))
    width = max(2, style.dot_radius // 2)
    radius = 2 * style.dot_radius + 2 + order * (width + 2)
    cv2.circle(image, centre, radius, WHITE, width + 2, cv2.LINE_AA)
    cv2.circle(image, centre, radius, color, width, cv2.LINE_AA)
    line_height = text_sprite(text, style.label_scale, style.label_thickness, style.halo).size[1]
    x0 = min(centre[0] + 3 * style.dot_radius + 3 * (width + 2), image.shape[1] - 1)
    y0 = max(round(centre[1] + (order - 1.5) * line_height), 0)
    draw_text(image, text, x0, y0, style.label_scale, style.label_thickness, style.halo, color)


def _caption(image: np.ndarray, caption: str, reply: msgs.MotionReply, style: Style) -> None:
    lines = [caption] if caption else []
    chosen = [
        f"{role} {label}"
        for role, label in (
            ("grasp", reply.grasp_keypoint),
            ("function", reply.function_keypoint),
            ("target", reply.target_keypoint),
        )
        if label
    ]
    lines.append(", ".join(chosen) or "no keypoints")
    pre = (
        f"{reply.pre_contact_tile} ({reply.pre_contact_height})" if reply.pre_contact_tile else "-"
    )
    post = (
        f"{reply.post_contact_tile} ({reply.post_contact_height})"
        if reply.post_contact_tile
        else "-"
    )
    lines.append(f"pre {pre} -> post {post}, angle {reply.target_angle}")
    sprites = [text_sprite(line, style.label_scale, 1, style.halo) for line in lines]
    width = max(sprite.size[0] for sprite in sprites) + 8
    height = sum(sprite.size[1] + 2 for sprite in sprites) + 6
    panel = image[:height, :width]
    panel[:] = panel // 2  # darkened, so the caption reads over the grid's tile names
    y = 4
    for line, sprite in zip(lines, sprites, strict=True):
        draw_text(image, line, 4, y, style.label_scale, 1, style.halo, WHITE)
        y += sprite.size[1] + 2
