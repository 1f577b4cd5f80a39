"""Per-tick action labels for recorded frames, from the robot state and the newest command.

A pose command is labelled with the twist that takes the measured fingertip to the commanded
pose in one control period, a twist command with its own twist, and a joint-space command (the
neutral pose) with the twist the fingertip actually made until the next tick -- known one tick
later, so :class:`ActionLabeler` hands each frame back one tick late, and the last one on
:meth:`ActionLabeler.flush`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from moka_rt import msgs
from moka_rt.dataset.actions import action_vector, twist_toward
from moka_rt.dataset.features import state_vector


@dataclass(frozen=True)
class LabelledFrame:
    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    payload: Any = None


@dataclass(frozen=True)
class _Pending:
    images: dict[str, np.ndarray]
    state: msgs.RobotState
    command: msgs.RobotCommand | None
    payload: Any


class ActionLabeler:
    def __init__(self, period_s: float, max_linear: float = 1.0, max_angular: float = 2.5) -> None:
        if period_s <= 0:
            raise ValueError(f"control period must be positive, got {period_s} s")
        self.period_s = period_s
        self.max_linear = max_linear
        self.max_angular = max_angular
        self._pending: _Pending | None = None

    def push(
        self,
        images: dict[str, np.ndarray],
        state: msgs.RobotState,
        command: msgs.RobotCommand | None,
        payload: Any = None,
    ) -> LabelledFrame | None:
        """Add this tick's observation; returns the previous tick's frame, now labelled."""
        previous, self._pending = self._pending, _Pending(images, state, command, payload)
        return self._label(previous, state) if previous is not None else None

    def flush(self) -> LabelledFrame | None:
        """The last frame (a joint command's twist counts as zero: there is no next state)."""
        previous, self._pending = self._pending, None
        return self._label(previous, None) if previous is not None else None

    def _label(self, frame: _Pending, next_state: msgs.RobotState | None) -> LabelledFrame:
        state, command = frame.state, frame.command
        zero = np.zeros(3)
        gripper = state.gripper_width if command is None else command.gripper
        if command is not None and command.mode == "pose" and command.position:
            linear, angular = twist_toward(
                state.ee_position,
                state.ee_quaternion,
                command.position,
                command.quaternion or state.ee_quaternion,
                self.period_s,
                max_linear=self.max_linear,
                max_angular=self.max_angular,
            )
        elif command is not None and command.mode == "twist":
            linear = np.asarray(command.linear or zero, dtype=float)
            angular = np.asarray(command.angular or zero, dtype=float)
        elif command is not None and next_state is not None:
            linear, angular = twist_toward(
                state.ee_position,
                state.ee_quaternion,
                next_state.ee_position,
                next_state.ee_quaternion,
                self.period_s,
                max_linear=self.max_linear,
                max_angular=self.max_angular,
            )
        else:
            linear, angular = zero, zero
        return LabelledFrame(
            frame.images,
            state_vector(
                state.ee_position, state.ee_quaternion, state.gripper_width, state.joint_positions
            ),
            action_vector(linear, angular, gripper),
            frame.payload,
        )
