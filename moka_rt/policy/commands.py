"""The ``robot/command`` messages a student sends: its action as a clipped end-effector twist,
and a zero twist to hold still when the arm's pose is not known (the pose hold where it is:
:func:`moka_rt.motion.wire.pose_hold`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from moka_rt import msgs


def action_command(
    action: np.ndarray, max_linear: float, max_angular: float, max_gripper: float
) -> msgs.RobotCommand:
    """The 7-D action ``[vx, vy, vz, wx, wy, wz, gripper]`` as a twist command, the linear and
    angular parts scaled down to their speed limits, the gripper clipped to ``[0, max]``."""
    return msgs.RobotCommand(
        stamp_ns=0,
        seq=0,
        mode="twist",
        linear=_clip(action[:3], max_linear),
        angular=_clip(action[3:6], max_angular),
        gripper=float(np.clip(action[6], 0.0, max_gripper)),
    )


def still_twist(gripper: float) -> msgs.RobotCommand:
    """Hold still without knowing the arm's pose: a zero twist, the gripper at ``gripper``."""
    return msgs.RobotCommand(
        stamp_ns=0, seq=0, mode="twist", linear=[0.0] * 3, angular=[0.0] * 3, gripper=gripper
    )


def _clip(vector: Sequence[float] | np.ndarray, limit: float) -> list[float]:
    norm = float(np.linalg.norm(vector))
    scale = limit / norm if norm > limit else 1.0
    return [float(v) * scale for v in vector]
