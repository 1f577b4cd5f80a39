"""Keypoint proposal on an object mask (DESIGN.md section 1 step 3).

One centre point that always lies inside the mask (the distance-transform maximum, so a ring or an
L shape still gets an inside point), then ``num_boundary`` points spread over the outer contour by
farthest point sampling. Noisy masks are cleaned first: specks and one-pixel spurs are opened away,
the largest connected component is kept and its small holes are filled.

With the frame's depth, an open container's centre goes on its floor: when part of the mask
lies at least ``recess`` metres deeper than the mask's top (its rim) and is enclosed by the rest
(it touches nowhere the mask's outline), the centre is the deepest pixel of that floor. The
distance-transform maximum of the whole mask is often on a wall instead: a box seen from a
slightly oblique camera shows its near outer wall, and a filler lying inside it hides part of
its floor.
"""

from __future__ import annotations

import cv2
import numpy as np

from moka_rt.perception.errors import MaskTooSmallError, PerceptionError

DEFAULT_MIN_AREA = 50
"""Smallest cleaned mask (pixels) keypoints are proposed on."""

MAX_HOLE_FRACTION = 0.02
"""Holes up to this fraction of the component's area are filled (a ring's hole is larger)."""

_OPEN_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def clean_mask(
    mask: np.ndarray,
    *,
    min_area: int = DEFAULT_MIN_AREA,
    max_hole_fraction: float = MAX_HOLE_FRACTION,
) -> np.ndarray:
    """The mask's largest connected component, despeckled, with holes up to
    ``max_hole_fraction`` of its area filled; bool, same shape as ``mask``.

    Raises :class:`MaskTooSmallError` when nothing of at least ``min_area`` pixels is left.
    """
    component, (x0, y0) = _largest_component_crop(mask, min_area, max_hole_fraction)
    cleaned = np.zeros(mask.shape, dtype=bool)
    h, w = component.shape[0] - 2, component.shape[1] - 2
    cleaned[y0 : y0 + h, x0 : x0 + w] = component[1:-1, 1:-1] != 0
    return cleaned


DEFAULT_RECESS = 0.015
"""Metres deeper than a mask's rim that a container's floor lies."""

_RIM_BAND_PX = 2
"""A floor must keep this many pixels clear of the mask's outline: walls enclose it."""


def propose_keypoints(
    mask: np.ndarray,
    num_boundary: int = 5,
    *,
    min_area: int = DEFAULT_MIN_AREA,
    depth: np.ndarray | None = None,
    recess: float = DEFAULT_RECESS,
) -> np.ndarray:
    """Candidate keypoints on ``mask`` (H x W, nonzero = object) as ``(1 + num_boundary, 2)``
    integer ``(x, y)`` pixels: the centre first, then the boundary points in sampling order.
    ``depth`` (H x W metres, optional) puts an open container's centre on its floor.

    Deterministic: the same mask always gives the same points. Raises
    :class:`MaskTooSmallError` for an empty mask or one smaller than ``min_area`` once cleaned.
    """
    if num_boundary < 0:
        raise PerceptionError(f"num_boundary must be >= 0, got {num_boundary}")
    padded, (x0, y0) = _largest_component_crop(mask, min_area, MAX_HOLE_FRACTION)
    offset = np.array([x0 - 1, y0 - 1])
    floor = None
    if depth is not None:
        if depth.shape[:2] != mask.shape[:2]:
            raise PerceptionError(f"depth {depth.shape} does not match the mask {mask.shape}")
        # The crop starts one pixel before the component's box: pad the depth by one too.
        h, w = padded.shape
        crop = np.pad(depth.astype(np.float64), 1)[y0 : y0 + h, x0 : x0 + w]
        seen = np.pad(mask != 0, 1)[y0 : y0 + h, x0 : x0 + w]
        floor = _enclosed_floor(padded, seen, crop, recess, min_area)
    centre = _inside_centre(floor if floor is not None else padded)
    points = [centre]
    if num_boundary:
        contour = _outer_contour(padded) + offset
        contour = _prefer_off_border(contour, mask.shape, num_boundary)
        if len(contour) < num_boundary:
            area = int(np.count_nonzero(padded))
            raise MaskTooSmallError(
                area,
                min_area,
                f"its contour has {len(contour)} distinct pixels, fewer than "
                f"num_boundary={num_boundary}",
            )
        points.extend(_farthest_point_sampling(contour, centre + offset, num_boundary))
    result = np.array(points, dtype=np.int64)
    result[0] += offset
    return result


def _largest_component_crop(
    mask: np.ndarray, min_area: int, max_hole_fraction: float
) -> tuple[np.ndarray, tuple[int, int]]:
    """The cleaned largest component cropped to its box with a one-pixel zero border (uint8),
    and the box's top-left corner in image pixels. The zero border makes the image edge count
    as background for the distance transform and the contour."""
    if mask.ndim != 2:
        raise PerceptionError(f"mask must be 2-D (H x W), got shape {mask.shape}")
    full = (mask != 0).view(np.uint8)
    bx, by, bw, bh = cv2.boundingRect(full)
    if bw == 0:
        raise MaskTooSmallError(0, min_area)
    # Work on the mask's box (one pixel wider for the opening, still inside the image).
    cx0, cy0 = max(bx - 1, 0), max(by - 1, 0)
    binary = full[cy0 : by + bh + 1, cx0 : bx + bw + 1]
    raw_area = int(np.count_nonzero(binary))
    opened = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _OPEN_KERNEL)
    # A mask thinner than the kernel would vanish when opened: keep it as it is then.
    source = opened if np.count_nonzero(opened) >= min_area else binary
    count, labels, stats, _ = cv2.connectedComponentsWithStats(source, connectivity=8)
    if count < 2:
        raise MaskTooSmallError(0, min_area, f"nothing left of {raw_area} px after cleaning")
    # argmax returns the first maximum: equal-sized components resolve in raster label order.
    label = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x0, y0, w, h, area = (int(v) for v in stats[label])
    if area < min_area:
        detail = f"largest clean part of a {raw_area} px mask" if area != raw_area else ""
        raise MaskTooSmallError(area, min_area, detail)
    padded = np.zeros((h + 2, w + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = labels[y0 : y0 + h, x0 : x0 + w] == label
    _fill_small_holes(padded, max(9, int(max_hole_fraction * area)))
    return padded, (x0 + cx0, y0 + cy0)


def _fill_small_holes(padded: np.ndarray, max_hole_area: int) -> None:
    """Fill, in place, background regions enclosed by the component of at most
    ``max_hole_area`` pixels (a ring's large hole stays open)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(1 - padded, connectivity=4)
    outside = labels[0, 0]
    for label in range(1, count):
        if label != outside and stats[label, cv2.CC_STAT_AREA] <= max_hole_area:
            padded[labels == label] = 1


def _inside_centre(padded: np.ndarray) -> np.ndarray:
    """The deepest pixel of the component (distance-transform maximum); among pixels within
    10 % of the maximum depth, the one nearest the component's centroid, then the first in
    raster order."""
    depth = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    deepest = float(depth.max())
    rows, cols = np.nonzero(depth >= deepest - max(1.0, 0.1 * deepest))
    ys, xs = np.nonzero(padded)
    cx, cy = xs.mean(), ys.mean()
    best = int(np.argmin((cols - cx) ** 2 + (rows - cy) ** 2))
    return np.array([cols[best], rows[best]], dtype=np.int64)


def _enclosed_floor(
    padded: np.ndarray, seen: np.ndarray, depth: np.ndarray, recess: float, min_area: int
) -> np.ndarray | None:
    """The largest part of the component at least ``recess`` deeper than its rim (the 10th
    percentile of its depths) that keeps clear of its outline, or ``None`` (not a container).
    Only pixels the mask itself holds (``seen``) count: a hole filled in the cleaning is often
    something lying in the container, not its floor."""
    inside = padded != 0
    valid = inside & seen & np.isfinite(depth) & (depth > 0)
    if np.count_nonzero(valid) < min_area:
        return None
    rim = float(np.percentile(depth[valid], 10))
    deep = (valid & (depth >= rim + recess)).astype(np.uint8)
    # Enclosed by the outer outline; holes (what lies in the container) do not count.
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outer = cv2.drawContours(np.zeros_like(padded), contours, -1, 1, thickness=cv2.FILLED)
    band = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * _RIM_BAND_PX + 1,) * 2)
    interior = cv2.erode(outer, band) != 0
    count, labels, stats, _ = cv2.connectedComponentsWithStats(deep, connectivity=8)
    if count < 2:
        return None
    label = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = labels == label
    if stats[label, cv2.CC_STAT_AREA] < max(min_area, 0.1 * np.count_nonzero(inside)):
        return None
    if np.any(region & ~interior):
        return None
    return region.astype(np.uint8)


def _outer_contour(padded: np.ndarray) -> np.ndarray:
    """The outer contour's distinct pixels ``(x, y)`` in tracing order, in crop coordinates."""
    contours, _ = cv2.findContours(padded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=len).reshape(-1, 2).astype(np.int64)
    _, first_seen = np.unique(contour, axis=0, return_index=True)
    return contour[np.sort(first_seen)]


def _prefer_off_border(
    contour: np.ndarray, shape: tuple[int, ...], num_boundary: int
) -> np.ndarray:
    """Drop contour pixels on the image border (where the image, not the object, ends) when
    enough others remain."""
    h, w = shape[:2]
    x, y = contour[:, 0], contour[:, 1]
    inner = contour[(x > 0) & (y > 0) & (x < w - 1) & (y < h - 1)]
    return inner if len(inner) >= num_boundary else contour


def _farthest_point_sampling(points: np.ndarray, centre: np.ndarray, k: int) -> list[np.ndarray]:
    """``k`` of ``points`` by farthest point sampling, starting at the point farthest from
    ``centre``; ties go to the first point in contour order."""
    coords = points.astype(np.float64)
    to_centre = np.sum((coords - centre) ** 2, axis=1)
    index = int(np.argmax(to_centre))
    chosen = [points[index]]
    # The centre counts at double distance: boundary points keep clear of the centre mark
    # without the ties an undiscounted centre would cause (every point of a disc is equally
    # far from it).
    nearest = np.minimum(np.sum((coords - coords[index]) ** 2, axis=1), 4.0 * to_centre)
    for _ in range(k - 1):
        index = int(np.argmax(nearest))
        chosen.append(points[index])
        nearest = np.minimum(nearest, np.sum((coords - coords[index]) ** 2, axis=1))
    return chosen
