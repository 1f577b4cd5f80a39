"""Errors of the motion package: one base, one subclass per stage (affordance, path, trajectory)."""

from __future__ import annotations


class MotionError(Exception):
    """Base of every motion error."""


class InvalidAffordanceError(MotionError, ValueError):
    """An affordance's points or target angle are not what the planner can use."""


class PathPlanningError(MotionError):
    """The affordance and the grasp do not make a path (e.g. a grasp keypoint but no grasp)."""


class TrajectoryError(MotionError):
    """Ruckig could not time the path within the limits, or the limits are invalid."""
