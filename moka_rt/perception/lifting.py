"""Lifting image points to 3D and back (DESIGN.md section 1 step 6).

Camera convention: OpenCV (x right, y down, z forward); ``intrinsics`` is the 3 x 3 matrix K with
integer pixel coordinates at pixel centres, ``extrinsics`` the 4 x 4 camera-to-world pose, depth in
metres along the camera's z axis. Depth holes (0, NaN, inf) are bridged by the nearest valid depth
on the object's mask, or near the pixel when there is no mask; the pixel's own ray is kept, so a
lifted keypoint projects back onto the pixel it came from.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from moka_rt.perception.errors import DepthMissingError, LiftingError
from moka_rt.perception.grid import TileGrid

HeightMode = Literal["same", "above"]
HEIGHT_MODES: tuple[str, ...] = ("same", "above")
DEFAULT_SEARCH_RADIUS = 15
"""How far (pixels) to look for valid depth around a pixel when no mask is given."""


def deproject(
    pixel_xy: tuple[int, int] | np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    extrinsics: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    search_radius: int = DEFAULT_SEARCH_RADIUS,
) -> np.ndarray:
    """The world point ``(3,)`` seen at integer pixel ``(x, y)``.

    Depth comes from the pixel when it is valid (and on ``mask`` if given), else from the nearest
    valid pixel on ``mask``, else (no mask) the nearest valid pixel within ``search_radius``.
    Raises :class:`DepthMissingError` when there is none.
    """
    K, T = _checked_camera(intrinsics, extrinsics)
    x, y = _checked_pixel(pixel_xy, depth)
    z = nearest_valid_depth((x, y), depth, mask, search_radius=search_radius)
    camera_point = np.array([(x - K[0, 2]) / K[0, 0] * z, (y - K[1, 2]) / K[1, 1] * z, z])
    return T[:3, :3] @ camera_point + T[:3, 3]


def project(world_points: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` (float ``x, y``) of world points ``(N, 3)``; a single ``(3,)`` point
    gives ``(2,)``. Raises :class:`LiftingError` for points not in front of the camera."""
    K, T = _checked_camera(intrinsics, extrinsics)
    points = np.asarray(world_points, dtype=np.float64)
    single = points.ndim == 1
    points = np.atleast_2d(points)
    if points.shape[1] != 3:
        raise LiftingError(f"world points must be (N, 3) or (3,), got {np.shape(world_points)}")
    camera = (points - T[:3, 3]) @ T[:3, :3]
    behind = np.count_nonzero(camera[:, 2] <= 0)
    if behind:
        raise LiftingError(f"{behind} of {len(points)} points are not in front of the camera")
    pixels = (camera @ K.T)[:, :2] / camera[:, 2:3]
    return pixels[0] if single else pixels


def nearest_valid_depth(
    pixel_xy: tuple[int, int],
    depth: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    search_radius: int = DEFAULT_SEARCH_RADIUS,
) -> float:
    """Depth at ``pixel_xy`` if valid (finite, > 0, on ``mask``), else the nearest valid one on
    ``mask`` or, without a mask, within ``search_radius`` pixels (square window)."""
    x, y = pixel_xy
    if mask is not None:
        if mask.shape != depth.shape[:2]:
            raise LiftingError(f"mask shape {mask.shape} does not match depth {depth.shape}")
        x0, y0 = 0, 0
        window = depth
        allowed = mask != 0
        where = "on the mask"
    else:
        x0, y0 = max(x - search_radius, 0), max(y - search_radius, 0)
        window = depth[y0 : y + search_radius + 1, x0 : x + search_radius + 1]
        allowed = np.ones(window.shape, dtype=bool)
        where = f"within {search_radius} px of ({x}, {y})"
    valid = allowed & np.isfinite(window) & (window > 0)
    if valid[y - y0, x - x0]:
        return float(window[y - y0, x - x0])
    rows, cols = np.nonzero(valid)
    if len(rows) == 0:
        raise DepthMissingError(f"no valid depth (finite and > 0) {where}")
    best = int(np.argmin((rows - (y - y0)) ** 2 + (cols - (x - x0)) ** 2))
    return float(window[rows[best], cols[best]])


def waypoint_from_tile(
    tile: str,
    grid: TileGrid,
    height_mode: str,
    reference_z: float,
    above_offset: float,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    extrinsics: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """A world waypoint in ``tile``: a pixel drawn inside the tile with ``rng``, lifted onto the
    surface seen there (depth holes bridged within the tile), with its z set to ``reference_z``
    (``"same"``) or ``reference_z + above_offset`` (``"above"``)."""
    if height_mode not in HEIGHT_MODES:
        raise LiftingError(f"height mode must be one of {HEIGHT_MODES}, got {height_mode!r}")
    if depth.shape[:2] != (grid.height, grid.width):
        raise LiftingError(
            f"depth is {depth.shape[1]}x{depth.shape[0]}, the grid {grid.width}x{grid.height}"
        )
    x0, y0, x1, y1 = grid.box(tile)
    in_tile = np.zeros(depth.shape[:2], dtype=bool)
    in_tile[y0:y1, x0:x1] = True
    pixel = grid.sample_pixel(tile, rng)
    try:
        point = deproject(pixel, depth, intrinsics, extrinsics, mask=in_tile)
    except DepthMissingError as error:
        raise DepthMissingError(f"tile {tile!r}: {error}") from error
    point[2] = reference_z + (above_offset if height_mode == "above" else 0.0)
    return point


def _checked_camera(intrinsics: np.ndarray, extrinsics: np.ndarray) -> tuple[np.ndarray, ...]:
    K = np.asarray(intrinsics, dtype=np.float64)
    T = np.asarray(extrinsics, dtype=np.float64)
    if K.shape != (3, 3):
        raise LiftingError(f"intrinsics must be a 3x3 matrix, got shape {K.shape}")
    if T.shape != (4, 4):
        raise LiftingError(f"extrinsics must be a 4x4 camera-to-world pose, got shape {T.shape}")
    return K, T


def _checked_pixel(pixel_xy: tuple[int, int] | np.ndarray, depth: np.ndarray) -> tuple[int, int]:
    if depth.ndim != 2:
        raise LiftingError(f"depth must be H x W, got shape {depth.shape}")
    x, y = (int(v) for v in np.asarray(pixel_xy).reshape(2))
    h, w = depth.shape
    if not (0 <= x < w and 0 <= y < h):
        raise LiftingError(f"pixel ({x}, {y}) is outside the {w}x{h} depth image")
    return x, y
