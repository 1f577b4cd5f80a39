"""Motion: affordances in 3D, the fingertip path that performs them, jerk-limited timing and the
pure core of the 5 Hz controller that tracks it."""

from moka_rt.motion.affordance import TARGET_DIRECTIONS, Affordance3D
from moka_rt.motion.clearance import safe_height_from_depth
from moka_rt.motion.errors import (
    InvalidAffordanceError,
    MotionError,
    PathPlanningError,
    TrajectoryError,
)
from moka_rt.motion.path import (
    PathConfig,
    PathPose,
    Phase,
    path_from_waypoints,
    plan_neutral_path,
    plan_path,
)
from moka_rt.motion.pose import top_down_quaternion, yaw_from_quaternion
from moka_rt.motion.tracking import (
    ExecutionStatus,
    ExecutorStep,
    MotionExecutor,
    PoseCommand,
    TrackingConfig,
)
from moka_rt.motion.trajectory import (
    MotionLimits,
    PoseSample,
    PoseTrajectory,
    plan_trajectory,
    sample_commands,
)

__all__ = [
    "TARGET_DIRECTIONS",
    "Affordance3D",
    "ExecutionStatus",
    "ExecutorStep",
    "InvalidAffordanceError",
    "MotionError",
    "MotionExecutor",
    "MotionLimits",
    "PathConfig",
    "PathPlanningError",
    "PathPose",
    "Phase",
    "PoseCommand",
    "PoseSample",
    "PoseTrajectory",
    "TrackingConfig",
    "TrajectoryError",
    "path_from_waypoints",
    "plan_neutral_path",
    "plan_path",
    "plan_trajectory",
    "safe_height_from_depth",
    "sample_commands",
    "top_down_quaternion",
    "yaw_from_quaternion",
]
