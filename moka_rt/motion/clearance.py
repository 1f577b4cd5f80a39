"""Safe travel height from a depth image: above everything the camera sees, plus a margin."""

from __future__ import annotations

import cv2
import numpy as np

from moka_rt.grasping.camera import check_camera, world_heights
from moka_rt.motion.errors import PathPlanningError


def safe_height_from_depth(
    depth: np.ndarray, K: np.ndarray, T: np.ndarray, margin: float = 0.08
) -> float:
    """World z ``margin`` metres above the highest surface in ``depth`` (HxW metres, camera
    ``K`` 3x3, ``T`` 4x4 camera-to-world).

    A 5x5 median filter first removes isolated bad readings (a single flying pixel would
    otherwise set the height); missing readings (0, NaN, inf) are ignored. The robot should
    be out of view (neutral pose) when the image is taken, or it counts as an obstacle.
    """
    depth = np.asarray(depth, dtype=np.float32)
    check_camera(depth, np.asarray(K), np.asarray(T))
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise PathPlanningError("safe height: the depth image has no valid reading")
    # Reductions with ``where`` instead of boolean indexing: no copy of the valid pixels.
    far = float(np.max(depth, where=valid, initial=0.0))
    filled = np.where(valid, depth, np.float32(far))
    heights = world_heights(cv2.medianBlur(filled, 5), np.asarray(K), np.asarray(T))
    return float(np.max(heights, where=valid, initial=-np.inf)) + margin
