"""The affordance of one subtask in world coordinates: what the motion planner is given.

Lifting (DESIGN.md section 1 step 6) turns MOKA's reply into these points; the simulator's
ground truth (:class:`moka_rt.sim.tasks.base.GroundTruthAffordance`) converts to the same type,
so the planner runs the same way on a VLM's reply and on a perfect one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from moka_rt.grasping.grasp import Grasp
from moka_rt.motion.errors import InvalidAffordanceError

if TYPE_CHECKING:
    from moka_rt.sim.tasks.base import GroundTruthAffordance

TARGET_DIRECTIONS: dict[str, np.ndarray | None] = {
    "forward": np.array([1.0, 0.0]),
    "backward": np.array([-1.0, 0.0]),
    "left": np.array([0.0, 1.0]),
    "right": np.array([0.0, -1.0]),
    "upward": None,
    "downward": None,
}
"""World-xy direction of each ``target_angle``; ``upward``/``downward`` have none a top-down
gripper can turn to (the planner keeps the grasp's yaw for them)."""

_POINTS = ("grasp", "function", "target", "pre_contact", "post_contact")


@dataclass(frozen=True, eq=False)
class Affordance3D:
    """Keypoints and waypoints of one subtask, world frame, metres; ``None`` where unused.

    ``grasp`` is the grasp keypoint (``None``: nothing is grasped), ``function`` the point of
    the tool that acts (``None``: the fingertip centre, or the grasp point when grasping),
    ``target`` where it acts, ``pre_contact``/``post_contact`` the waypoints before and after,
    with their heights already resolved (``same``/``above`` applied by lifting).
    """

    grasp: np.ndarray | None
    function: np.ndarray | None
    target: np.ndarray | None
    pre_contact: np.ndarray | None
    post_contact: np.ndarray | None
    target_angle: str = "forward"
    release: bool = True
    """Whether the gripper opens after the last waypoint."""
    grasp_yaw: float | None = None
    """A known good grasp yaw (the simulator's scripted one); ``None`` from a VLM reply."""
    place_turn: float = 0.0
    """Radians the held object turns about the vertical on its way to the target (putting an
    elongated object into an elongated container lines their long axes up)."""

    def __post_init__(self) -> None:
        for name in _POINTS:
            value = getattr(self, name)
            if value is None:
                continue
            point = np.asarray(value, dtype=float).reshape(-1)
            if point.shape != (3,) or not np.all(np.isfinite(point)):
                raise InvalidAffordanceError(
                    f"affordance {name} must be 3 finite numbers (world metres), got {value!r}"
                )
            object.__setattr__(self, name, point)
        if self.target_angle not in TARGET_DIRECTIONS:
            raise InvalidAffordanceError(
                f"target_angle {self.target_angle!r} is not one of {list(TARGET_DIRECTIONS)}"
            )
        if self.grasp_yaw is not None and not math.isfinite(self.grasp_yaw):
            raise InvalidAffordanceError(f"grasp_yaw must be finite, got {self.grasp_yaw}")
        if not math.isfinite(self.place_turn) or abs(self.place_turn) > math.pi:
            raise InvalidAffordanceError(
                f"place_turn must be finite radians in [-pi, pi], got {self.place_turn}"
            )

    @classmethod
    def from_ground_truth(cls, truth: GroundTruthAffordance) -> Affordance3D:
        """The same affordance from the simulator's ground truth."""
        return cls(
            grasp=truth.grasp,
            function=truth.function,
            target=truth.target,
            pre_contact=truth.pre_contact,
            post_contact=truth.post_contact,
            target_angle=truth.target_angle,
            release=truth.release,
            grasp_yaw=truth.grasp_yaw,
        )

    def waypoints(self) -> list[tuple[str, np.ndarray]]:
        """The points the function point passes, in order, as (phase name, point)."""
        named = (("pre_contact", self.pre_contact), ("target", self.target))
        named += (("post_contact", self.post_contact),)
        return [(name, point) for name, point in named if point is not None]

    def known_grasp(self, width: float = 0.0) -> Grasp:
        """A grasp at the grasp keypoint with the known ``grasp_yaw`` (scripted solutions).

        Raises :class:`InvalidAffordanceError` when either is missing.
        """
        if self.grasp is None or self.grasp_yaw is None:
            raise InvalidAffordanceError(
                "known_grasp needs both a grasp keypoint and grasp_yaw; got "
                f"grasp={self.grasp}, grasp_yaw={self.grasp_yaw}"
            )
        return Grasp(position=self.grasp, yaw=self.grasp_yaw, width=width)
