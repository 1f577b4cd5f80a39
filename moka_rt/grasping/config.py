"""Parameters of the antipodal grasp sampler."""

from __future__ import annotations

from dataclasses import dataclass

from moka_rt.grasping.errors import InvalidGraspInputError

Box = tuple[int, int, int, int]
"""Pixel box ``(x0, y0, x1, y1)``, ``x1``/``y1`` exclusive."""


@dataclass(frozen=True)
class AntipodalConfig:
    """Parameters of :class:`AntipodalGraspSampler` (metres, radians, pixels)."""

    num_grasps: int = 30
    friction_coef: float = 0.5
    """Coulomb friction: the cone half-angle is ``atan(friction_coef)``."""
    max_width: float = 0.08
    """Gripper's full opening."""
    min_width: float = 0.005
    """Narrowest object the jaws can hold."""
    finger_width: float = 0.02
    """Extent of a jaw pad across the closing axis (checked for collisions)."""
    finger_thickness: float = 0.01
    """Extent of a jaw along the closing axis, outside the contact."""
    jaw_clearance: float = 0.005
    """Free space wanted between an open jaw and the object on each side."""
    depth_offset: float = 0.02
    """How far below the top surface the fingertip centre goes."""
    table_clearance: float = 0.0125
    """The fingertip centre stays at least this high above the table: the Panda's pads reach
    9 mm below it, and the simulated arm clips fingertip targets at 12 mm."""
    box_margin_px: int = 10
    """Edges this far outside the box still count (a box drawn slightly too tight)."""
    edge_jump: float = 0.004
    """Depth step (m) between neighbouring pixels that marks a silhouette edge."""
    max_edge_points: int = 400
    """Edge points (a random subset beyond this) that each cast one ray straight inward."""
    max_samples: int = 2000
    """Closing rays cast in all: the straight ones plus rays from random edge points turned by
    a random angle inside the friction cone."""
    nms_distance: float = 0.01
    """Grasps whose centres are closer than this and whose yaws are within ``nms_angle``
    suppress each other."""
    nms_angle: float = 0.35
    seed: int = 0

    def __post_init__(self) -> None:
        checks = {
            "num_grasps >= 1": self.num_grasps >= 1,
            "friction_coef > 0": self.friction_coef > 0,
            "0 < min_width < max_width": 0 < self.min_width < self.max_width,
            "max_width - 2 * jaw_clearance > min_width": self.max_width - 2 * self.jaw_clearance
            > self.min_width,
            "finger_width, finger_thickness, jaw_clearance >= 0": min(
                self.finger_width, self.finger_thickness, self.jaw_clearance
            )
            >= 0,
            "box_margin_px >= 0": self.box_margin_px >= 0,
            "edge_jump > 0": self.edge_jump > 0,
            "max_edge_points >= 2": self.max_edge_points >= 2,
            "max_samples >= 1": self.max_samples >= 1,
        }
        failed = [name for name, ok in checks.items() if not ok]
        if failed:
            raise InvalidGraspInputError(f"invalid AntipodalConfig {self}: expected {failed}")

    @property
    def widest(self) -> float:
        """Widest object the open jaws take with ``jaw_clearance`` to spare on each side."""
        return self.max_width - 2 * self.jaw_clearance
