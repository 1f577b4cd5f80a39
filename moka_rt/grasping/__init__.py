"""Grasp sampling: antipodal top-down grasps from a depth image and the choice of one of them."""

from moka_rt.grasping.antipodal import AntipodalGraspSampler
from moka_rt.grasping.config import AntipodalConfig
from moka_rt.grasping.errors import (
    GraspingError,
    GraspSelectionError,
    InvalidGraspInputError,
    NoGraspFoundError,
)
from moka_rt.grasping.grasp import Grasp, closing_axis, select_grasp, yaw_for_closing_axis

__all__ = [
    "AntipodalConfig",
    "AntipodalGraspSampler",
    "Grasp",
    "GraspSelectionError",
    "GraspingError",
    "InvalidGraspInputError",
    "NoGraspFoundError",
    "closing_axis",
    "select_grasp",
    "yaw_for_closing_axis",
]
