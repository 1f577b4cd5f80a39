"""The features of a MOKA-RT demonstration: proprioception, the 7-D action, cameras.

``observation.state`` is the proprioception vector (fingertip position and orientation, gripper
opening, joint positions); ``action`` is the end-effector twist plus the commanded gripper
opening, as the paper's robot is driven: ``[vx, vy, vz, wx, wy, wz, gripper]`` (world frame,
m/s, rad/s, m). Camera ``top`` is stored as the feature ``observation.images.top``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

STATE_NAMES: tuple[str, ...] = (
    "ee_x",
    "ee_y",
    "ee_z",
    "ee_qw",
    "ee_qx",
    "ee_qy",
    "ee_qz",
    "gripper_width",
    *(f"joint_{i}" for i in range(1, 8)),
)
ACTION_NAMES: tuple[str, ...] = ("vx", "vy", "vz", "wx", "wy", "wz", "gripper")
DEFAULT_CAMERAS: tuple[str, ...] = ("top", "front", "wrist")
IMAGE_PREFIX = "observation.images."


def image_key(camera: str) -> str:
    """The LeRobot feature name of a camera's frames."""
    return f"{IMAGE_PREFIX}{camera}"


def state_vector(
    ee_position: Sequence[float],
    ee_quaternion: Sequence[float],
    gripper_width: float,
    joint_positions: Sequence[float],
) -> np.ndarray:
    """The ``observation.state`` vector (float32, ``len(STATE_NAMES)``) of a robot state."""
    values = [*ee_position, *ee_quaternion, gripper_width, *joint_positions]
    if len(values) != len(STATE_NAMES):
        raise ValueError(
            f"proprioception has {len(values)} values; expected {len(STATE_NAMES)} "
            f"({', '.join(STATE_NAMES)})"
        )
    return np.asarray(values, dtype=np.float32)
