"""Silhouette edges and closing rays on a depth crop: the image side of grasp sampling.

Pixels on the near side of a depth step are an object's silhouette; the depth gradient there is
the outward surface normal. A closing ray starts at such a pixel, heads inward (turned by a
given angle) and marches across the object until the depth steps away again: the last pixel on
the object is the opposite contact. Pixels are image ``(x, y)`` (column, row) throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from moka_rt.grasping.camera import pixels_to_world, world_heights
from moka_rt.grasping.config import AntipodalConfig, Box
from moka_rt.grasping.errors import InvalidGraspInputError, NoGraspFoundError


@dataclass(frozen=True)
class DepthCrop:
    """The part of the image the sampler works on, with per-pixel world heights."""

    x0: int
    y0: int
    """Image pixel of the crop's top-left corner."""
    depth: np.ndarray
    heights: np.ndarray
    """World z of every crop pixel."""
    metres_per_px: float
    """Size of a pixel at the nearest surface in the box (the smallest one)."""
    mask: np.ndarray | None
    """The object's segmentation on the crop, grown by 2 pixels, if one was given."""


class ContactPairs(NamedTuple):
    """Candidate contact pairs: image pixels, world points, closing axes (world xy), distance
    along the axis, estimated object width, and the smaller normal-to-axis cosine."""

    a: np.ndarray
    b: np.ndarray
    pa: np.ndarray
    pb: np.ndarray
    axis: np.ndarray
    dist: np.ndarray
    width: np.ndarray
    cos_min: np.ndarray


def crop_depth(
    cfg: AntipodalConfig,
    depth: np.ndarray,
    K: np.ndarray,
    T: np.ndarray,
    box: Box,
    mask: np.ndarray | None,
) -> DepthCrop:
    """The box plus a margin wide enough for the jaw collision checks, missing readings filled
    with the farthest depth (treated as background), ``mask`` cropped and grown by 2 pixels."""
    h, w = depth.shape
    x0, y0, x1, y1 = (int(b) for b in box)
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise InvalidGraspInputError(
            f"box {box} must be a non-empty (x0, y0, x1, y1) inside the {w}x{h} image"
        )
    inside = depth[y0:y1, x0:x1]
    valid = np.isfinite(inside) & (inside > 0)
    if not valid.any():
        raise NoGraspFoundError(f"no valid depth inside box {box}")
    # The jaws land outside the box: widen the crop enough to check them for collisions.
    metres_per_px = float(inside[valid].min()) / K[0, 0]
    jaw_reach = cfg.jaw_clearance + cfg.finger_thickness + cfg.finger_width / 2
    margin = max(cfg.box_margin_px, math.ceil(jaw_reach / metres_per_px) + 2)
    cx0, cy0 = max(0, x0 - margin), max(0, y0 - margin)
    cx1, cy1 = min(w, x1 + margin), min(h, y1 + margin)
    crop = depth[cy0:cy1, cx0:cx1]
    valid = np.isfinite(crop) & (crop > 0)
    if not valid.all():
        crop = np.where(valid, crop, crop[valid].max()).astype(np.float32)
    if mask is not None:
        if np.shape(mask) != depth.shape:
            raise InvalidGraspInputError(
                f"mask shape {np.shape(mask)} must equal the depth image's {depth.shape}"
            )
        near = np.asarray(mask[cy0:cy1, cx0:cx1], dtype=np.uint8)
        mask = cv2.dilate(near, np.ones((5, 5), np.uint8)).astype(bool)
    heights = world_heights(crop, K, T, cx0, cy0)
    return DepthCrop(cx0, cy0, crop, heights, metres_per_px, mask)


def normal_field(crop: DepthCrop, K: np.ndarray) -> np.ndarray:
    """Depth gradient per crop pixel as a metric direction in the camera's xy plane (HxWx2).

    Depth grows away from an object, so at its silhouette this is the outward normal. A 5x5
    Sobel of the lightly smoothed depth: a 3x3 kernel on a pixel staircase (a slanted edge)
    errs by about 17 degrees at the median, this by about 1.
    """
    smooth = cv2.GaussianBlur(crop.depth, (5, 5), 0)
    gu = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=5)
    gv = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=5)
    return np.stack((gu * np.float32(K[0, 0]), gv * np.float32(K[1, 1])), axis=-1)


def ray_starts(
    cfg: AntipodalConfig, crop: DepthCrop, normals: np.ndarray, box: Box, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """First-contact pixels (image x, y) on silhouette edges inside the box plus margin, and
    the angle by which each closing ray turns away from the inward normal.

    Every edge point casts one ray straight inward; the remaining ``max_samples`` rays start
    at random edge points and turn by a random angle inside the friction cone.
    """
    d = crop.depth
    step = cv2.dilate(d, np.ones((3, 3), np.uint8)) - d
    edge = (step > cfg.edge_jump) & (np.abs(normals).sum(axis=-1) > 0)
    x0, y0, x1, y1 = box
    m = cfg.box_margin_px
    window = np.zeros_like(edge)
    window[
        max(0, y0 - m - crop.y0) : y1 + m - crop.y0, max(0, x0 - m - crop.x0) : x1 + m - crop.x0
    ] = True
    if crop.mask is not None:
        window &= crop.mask
    ey, ex = np.nonzero(edge & window)
    if ex.size < 2:
        raise NoGraspFoundError(
            f"no depth edges (steps above {cfg.edge_jump * 1000:.0f} mm) in box {box}: the "
            "object is flat against its surroundings or outside the box"
        )
    if ex.size > cfg.max_edge_points:
        pick = np.sort(rng.choice(ex.size, cfg.max_edge_points, replace=False))
        ex, ey = ex[pick], ey[pick]
    extra = max(0, cfg.max_samples - ex.size)
    pick = rng.integers(ex.size, size=extra)
    cone = math.atan(cfg.friction_coef)
    starts = np.concatenate((np.stack((ex, ey), 1), np.stack((ex[pick], ey[pick]), 1)))
    angles = np.concatenate((np.zeros(ex.size), rng.uniform(-cone, cone, extra)))
    return starts + np.array([crop.x0, crop.y0]), angles


def cast_contacts(
    cfg: AntipodalConfig,
    crop: DepthCrop,
    K: np.ndarray,
    T: np.ndarray,
    normals: np.ndarray,
    starts: np.ndarray,
    angles: np.ndarray,
    reach: float,
) -> ContactPairs:
    """March each ray across the object from its start, at most ``reach`` metres, until the
    depth steps away (the far side's silhouette); the last pixel on the object is the
    second contact. A ray that finds no far side ends at its start (distance 0).

    The closing axis is the ray's direction, not the line between the two rounded contact
    pixels, which on a thin object would tilt it by several degrees.
    """
    n = normals[starts[:, 1] - crop.y0, starts[:, 0] - crop.x0].astype(np.float64)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    c, s = np.cos(angles), np.sin(angles)
    inward = -np.stack((c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1]), axis=1)
    # A metric direction in the camera plane becomes a pixel direction scaled by fx, fy.
    step = inward * np.array([K[0, 0], K[1, 1]])
    step = (step / np.linalg.norm(step, axis=1, keepdims=True)).astype(np.float32)
    t = np.arange(math.ceil(reach / crop.metres_per_px) + 3, dtype=np.float32)
    h, w = crop.depth.shape
    local = (starts - np.array([crop.x0, crop.y0])).astype(np.float32)
    cols = np.rint(local[:, None, 0] + t * step[:, None, 0]).astype(np.intp)
    rows = np.rint(local[:, None, 1] + t * step[:, None, 1]).astype(np.intp)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    along = crop.depth.ravel()[np.clip(rows, 0, h - 1) * w + np.clip(cols, 0, w - 1)]
    drop = (np.diff(along, axis=1) > cfg.edge_jump) & inside[:, 1:]
    last = np.where(drop.any(axis=1), np.argmax(drop, axis=1), 0)
    ray = np.arange(len(last))
    b = np.stack((cols[ray, last], rows[ray, last]), 1) + np.array([crop.x0, crop.y0])
    a = starts
    axis = inward @ T[:2, :2].T
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    pa, pb = _world(crop, K, T, a), _world(crop, K, T, b)
    dist = np.sum((pb[:, :2] - pa[:, :2]) * axis, axis=1)
    cos_a = -np.sum(_world_normals(normals, T, crop, a) * axis, axis=1)
    cos_b = np.sum(_world_normals(normals, T, crop, b) * axis, axis=1)
    # Contact pixels are the object's outermost pixels; its true rim lies half a pixel out.
    width = dist + crop.depth[a[:, 1] - crop.y0, a[:, 0] - crop.x0] / K[0, 0]
    return ContactPairs(a, b, pa, pb, axis, dist, width, np.minimum(cos_a, cos_b))


def _world(crop: DepthCrop, K: np.ndarray, T: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    d = crop.depth[pixels[:, 1] - crop.y0, pixels[:, 0] - crop.x0].astype(np.float64)
    return pixels_to_world(
        pixels[:, 0].astype(np.float64), pixels[:, 1].astype(np.float64), d, K, T
    )


def _world_normals(
    normals: np.ndarray, T: np.ndarray, crop: DepthCrop, pixels: np.ndarray
) -> np.ndarray:
    """Unit outward normals in the world's xy plane at image ``pixels``."""
    n = normals[pixels[:, 1] - crop.y0, pixels[:, 0] - crop.x0].astype(np.float64)
    world = n @ T[:2, :2].T
    return world / np.maximum(np.linalg.norm(world, axis=1, keepdims=True), 1e-12)


def heights_at(crop: DepthCrop, pixels: np.ndarray) -> np.ndarray:
    """World heights at image pixels ``pixels[..., (x, y)]``, clipped to the crop."""
    cols = np.clip(np.rint(pixels[..., 0]).astype(np.intp) - crop.x0, 0, crop.depth.shape[1] - 1)
    rows = np.clip(np.rint(pixels[..., 1]).astype(np.intp) - crop.y0, 0, crop.depth.shape[0] - 1)
    return crop.heights[rows, cols]
