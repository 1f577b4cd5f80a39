"""Pinhole camera geometry shared by the grasp sampler and the motion planner's clearance.

Convention (as :class:`moka_rt.msgs.CameraFrame`): OpenCV camera frame (x right, y down, z
forward), ``K`` the 3x3 intrinsics, ``T`` the 4x4 camera-to-world pose, depth in metres along z.
"""

from __future__ import annotations

import numpy as np

from moka_rt.grasping.errors import InvalidGraspInputError


def check_camera(depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> None:
    """Raise :class:`InvalidGraspInputError` unless ``depth`` is HxW and ``K``/``T`` are 3x3/4x4."""
    if depth.ndim != 2:
        raise InvalidGraspInputError(f"depth must be an HxW array, got shape {depth.shape}")
    if np.shape(K) != (3, 3):
        raise InvalidGraspInputError(f"intrinsics must be 3x3, got shape {np.shape(K)}")
    if np.shape(T) != (4, 4):
        raise InvalidGraspInputError(f"extrinsics must be 4x4, got shape {np.shape(T)}")


def pixels_to_world(
    u: np.ndarray, v: np.ndarray, depth: np.ndarray, K: np.ndarray, T: np.ndarray
) -> np.ndarray:
    """World points (..., 3) of pixels ``(u, v)`` (column, row; any shape) at ``depth`` metres."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    camera = np.stack(((u - cx) / fx * depth, (v - cy) / fy * depth, depth), axis=-1)
    return camera @ T[:3, :3].T + T[:3, 3]


def world_heights(
    depth: np.ndarray, K: np.ndarray, T: np.ndarray, x0: int = 0, y0: int = 0
) -> np.ndarray:
    """World z of every pixel of ``depth`` (a crop whose top-left pixel is ``(x0, y0)``)."""
    h, w = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xs = (np.arange(x0, x0 + w, dtype=np.float32) - cx) / fx
    ys = (np.arange(y0, y0 + h, dtype=np.float32) - cy) / fy
    r = np.asarray(T, dtype=np.float32)[2]
    return depth * (r[0] * xs[None, :] + r[1] * ys[:, None] + r[2]) + r[3]
