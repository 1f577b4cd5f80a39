"""Antipodal top-down grasp sampling from a depth image, Dex-Net 2.0 style.

The depth image is cropped to the object's box plus a margin, silhouette edges and their outward
normals come from the depth gradient, and closing rays cast inward from edge points (straight
along the normal and turned at random inside the friction cone) find the opposite contacts
(:mod:`moka_rt.grasping.silhouette`). A pair is a grasp when both normals hold the closing axis
inside their friction cones and the object's width there fits the gripper. Each grasp gets a
height (the top surface between the contacts minus a depth offset, never below the table), a
collision check of both descending jaws, a score (antipodality, equal contact heights, closeness
to the object's centre), and non-maximum suppression spreads the survivors. Everything is
vectorised and seeded: the same inputs and seed give the same grasps.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from moka_rt.grasping.camera import check_camera, pixels_to_world
from moka_rt.grasping.config import AntipodalConfig, Box
from moka_rt.grasping.errors import NoGraspFoundError
from moka_rt.grasping.grasp import Grasp
from moka_rt.grasping.silhouette import (
    ContactPairs,
    DepthCrop,
    cast_contacts,
    crop_depth,
    heights_at,
    normal_field,
    ray_starts,
)

logger = logging.getLogger(__name__)

_LINE_SAMPLES = 9
"""Points sampled along the closing line to find the top surface between the jaws."""


class AntipodalGraspSampler:
    """Samples top-down antipodal grasps of the object inside a pixel box."""

    def __init__(self, config: AntipodalConfig | None = None) -> None:
        self.config = config or AntipodalConfig()

    def sample(
        self,
        depth: np.ndarray,
        intrinsics: np.ndarray,
        extrinsics: np.ndarray,
        box: Box,
        rng: np.random.Generator | int | None = None,
        table_z: float | None = None,
        mask: np.ndarray | None = None,
    ) -> list[Grasp]:
        """Up to ``num_grasps`` grasps, best first, of the object in ``box``.

        ``depth`` HxW metres (0, NaN or inf = no reading), ``intrinsics`` 3x3, ``extrinsics``
        4x4 camera-to-world (OpenCV camera frame). ``rng`` is a generator or a seed (default
        ``config.seed``). ``table_z`` is the table's world height, estimated from the crop's
        lowest surface when ``None``. ``mask`` (HxW bool, optional) is the object's
        segmentation: when given, both contacts must lie on it (within 2 pixels), which keeps
        grasps off neighbours inside the box. Raises :class:`NoGraspFoundError` with the
        reason when the object has no grasp (e.g. it is wider than the gripper).
        """
        cfg = self.config
        K = np.asarray(intrinsics, dtype=np.float64)
        T = np.asarray(extrinsics, dtype=np.float64)
        check_camera(np.asarray(depth), K, T)
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(cfg.seed if rng is None else rng)
        crop = crop_depth(cfg, np.asarray(depth, dtype=np.float32), K, T, box, mask)
        if table_z is None:
            low = crop.heights.size // 100
            table_z = float(np.partition(crop.heights.ravel(), low)[low])

        normals = normal_field(crop, K)
        starts, angles = ray_starts(cfg, crop, normals, box, rng)
        pairs = cast_contacts(cfg, crop, K, T, normals, starts, angles, cfg.widest)
        ok = self._fits(pairs)
        if crop.mask is not None:
            ok &= crop.mask[pairs.b[:, 1] - crop.y0, pairs.b[:, 0] - crop.x0]
        if not ok.any():
            # March twice as far to say whether the object is too wide or has no far side.
            wide = cast_contacts(cfg, crop, K, T, normals, starts, angles, 2 * cfg.max_width)
            raise NoGraspFoundError(self._why_none(box, wide))
        a, b, pa, pb, axis, dist, width, cos_min = (x[ok] for x in pairs)

        centres = 0.5 * (pa[:, :2] + pb[:, :2])
        yaw = np.remainder(np.arctan2(axis[:, 1], axis[:, 0]), math.pi) - math.pi / 2
        top = self._top_between(crop, a, b)
        grasp_z = np.maximum(top - cfg.depth_offset, table_z + cfg.table_clearance)
        free = self._jaws_free(crop, a, b, dist, grasp_z)
        if not free.any():
            raise NoGraspFoundError(
                f"all {free.size} antipodal pairs in box {box} collide: the surface beside the "
                "contacts is higher than the fingertips (crowded or concave object)"
            )
        a, b, pa, pb, centres, width, yaw, grasp_z, cos_min = (
            x[free] for x in (a, b, pa, pb, centres, width, yaw, grasp_z, cos_min)
        )

        score = self._score(crop, K, T, box, table_z, pa, pb, cos_min, centres)
        return [
            Grasp(
                position=np.array([*centres[k], grasp_z[k]]),
                yaw=float(yaw[k]),
                width=float(width[k]),
                score=float(score[k]),
                contacts=((int(a[k, 0]), int(a[k, 1])), (int(b[k, 0]), int(b[k, 1]))),
            )
            for k in self._suppress(centres, yaw, score)
        ]

    def _antipodal(self, pairs: ContactPairs) -> np.ndarray:
        cone = math.cos(math.atan(self.config.friction_coef))
        return (pairs.cos_min >= cone) & (pairs.dist > 0)

    def _fits(self, pairs: ContactPairs) -> np.ndarray:
        """Which contact pairs are antipodal and fit between the open jaws."""
        cfg = self.config
        fits = (pairs.width >= cfg.min_width) & (pairs.width <= cfg.widest)
        return self._antipodal(pairs) & fits

    def _why_none(self, box: Box, pairs: ContactPairs) -> str:
        """Why no pair fits, from contacts found with a longer reach."""
        cfg = self.config
        antipodal = self._antipodal(pairs)
        if antipodal.any():
            return (
                f"the object in box {box} does not fit the gripper: its narrowest antipodal "
                f"width is {pairs.width[antipodal].min() * 100:.1f} cm, the gripper holds "
                f"{cfg.min_width * 100:.1f}-{cfg.widest * 100:.1f} cm"
            )
        return (
            f"none of {len(pairs.dist)} closing rays in box {box} found an opposite side within "
            f"the friction cone (friction coefficient {cfg.friction_coef}) inside "
            f"{2 * cfg.max_width * 100:.0f} cm: the object is much wider than the gripper or open"
        )

    def _top_between(self, crop: DepthCrop, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Highest surface on the closing line between contact pixels ``a`` and ``b``."""
        t = np.linspace(0.0, 1.0, _LINE_SAMPLES)
        line = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
        return heights_at(crop, line).max(axis=1)

    def _jaws_free(
        self, crop: DepthCrop, a: np.ndarray, b: np.ndarray, width: np.ndarray, grasp_z: np.ndarray
    ) -> np.ndarray:
        """Whether the surface under both descending jaws stays below the fingertips.

        Each jaw is checked on a 2 x 3 grid of points: ``jaw_clearance`` and
        ``jaw_clearance + finger_thickness`` beyond its contact, across the pad's width.
        """
        cfg = self.config
        axis = (b - a) / np.maximum(width, 1e-6)[:, None]  # pixels per metre along the axis
        perp = np.stack((-axis[:, 1], axis[:, 0]), axis=1)
        along = np.array([cfg.jaw_clearance, cfg.jaw_clearance + cfg.finger_thickness])
        across = np.array([-0.5, 0.0, 0.5]) * cfg.finger_width
        offsets = (
            along[None, :, None, None] * axis[:, None, None, :]
            + across[None, None, :, None] * perp[:, None, None, :]
        ).reshape(len(a), -1, 2)
        # The across offsets are symmetric, so subtracting them mirrors only the along part.
        jaw_a = a[:, None, :] - offsets
        jaw_b = b[:, None, :] + offsets
        highest = np.maximum(
            heights_at(crop, jaw_a).max(axis=1), heights_at(crop, jaw_b).max(axis=1)
        )
        return highest < grasp_z + 0.002

    def _score(
        self,
        crop: DepthCrop,
        K: np.ndarray,
        T: np.ndarray,
        box: Box,
        table_z: float,
        pa: np.ndarray,
        pb: np.ndarray,
        cos_min: np.ndarray,
        centres: np.ndarray,
    ) -> np.ndarray:
        """Antipodality, equal contact heights and closeness to the object's centre, in [0, 1]."""
        cone = math.cos(math.atan(self.config.friction_coef))
        antipodality = (cos_min - cone) / (1.0 - cone)
        consistency = np.exp(-np.abs(pa[:, 2] - pb[:, 2]) / 0.01)
        x0, y0, x1, y1 = box
        sub = (slice(y0 - crop.y0, y1 - crop.y0), slice(x0 - crop.x0, x1 - crop.x0))
        rows, cols = np.nonzero(crop.heights[sub] > table_z + self.config.edge_jump)
        contacts = np.concatenate((pa[:, :2], pb[:, :2]))
        if rows.size:
            u = (cols + x0).astype(np.float64)
            v = (rows + y0).astype(np.float64)
            centroid = pixels_to_world(u, v, crop.depth[sub][rows, cols], K, T)[:, :2].mean(0)
        else:
            centroid = contacts.mean(axis=0)
        radius = max(float(np.linalg.norm(contacts - centroid, axis=1).max()), 1e-3)
        closeness = 1.0 - np.minimum(np.linalg.norm(centres - centroid, axis=1) / radius, 1.0)
        return 0.5 * antipodality + 0.2 * consistency + 0.3 * closeness

    def _suppress(self, centres: np.ndarray, yaw: np.ndarray, score: np.ndarray) -> list[int]:
        """Greedy non-maximum suppression; indices of the kept grasps, best first."""
        cfg = self.config
        remaining = np.argsort(-score, kind="stable")
        kept: list[int] = []
        while remaining.size and len(kept) < cfg.num_grasps:
            best = int(remaining[0])
            kept.append(best)
            near = np.linalg.norm(centres[remaining] - centres[best], axis=1) < cfg.nms_distance
            turn = np.abs(
                np.remainder(yaw[remaining] - yaw[best] + math.pi / 2, math.pi) - math.pi / 2
            )
            remaining = remaining[~(near & (turn < cfg.nms_angle))]
        if len(kept) < cfg.num_grasps:
            logger.debug("kept %d of %d grasps after suppression", len(kept), cfg.num_grasps)
        return kept
