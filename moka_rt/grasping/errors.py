"""Errors of the grasping package: one base, one subclass per way a grasp request can fail."""

from __future__ import annotations


class GraspingError(Exception):
    """Base of every grasping error."""


class InvalidGraspInputError(GraspingError, ValueError):
    """The depth image, camera matrices, box or configuration do not fit together."""


class NoGraspFoundError(GraspingError):
    """The object in the box has no antipodal grasp that fits the gripper; ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"no grasp found: {reason}")
        self.reason = reason


class GraspSelectionError(GraspingError):
    """No sampled grasp lies close enough to the grasp keypoint."""
