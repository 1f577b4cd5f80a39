"""Conversions between motion paths and wire messages."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from moka_rt import msgs
from moka_rt.motion.path import PathPose, Phase


def path_to_msgs(path: Sequence[PathPose]) -> list[msgs.PathPoseMsg]:
    return [
        msgs.PathPoseMsg(
            position=[float(v) for v in p.position],
            yaw=float(p.yaw),
            gripper=float(p.gripper),
            phase=str(p.phase),
            settle_s=float(p.settle_s),
            max_speed=float(p.max_speed or 0.0),
        )
        for p in path
    ]


def path_from_msgs(poses: Sequence[msgs.PathPoseMsg]) -> list[PathPose]:
    return [
        PathPose(
            np.array(p.position), p.yaw, p.gripper, Phase(p.phase), p.settle_s, p.max_speed or None
        )
        for p in poses
    ]


def pose_hold(state: msgs.RobotState, gripper: float | None = None) -> msgs.RobotCommand:
    """A pose command that holds the fingertip where ``state`` has it, the gripper at
    ``gripper`` (default: its width in ``state``)."""
    return msgs.RobotCommand(
        stamp_ns=0,
        seq=0,
        mode="pose",
        position=list(state.ee_position),
        quaternion=list(state.ee_quaternion),
        gripper=state.gripper_width if gripper is None else gripper,
    )
