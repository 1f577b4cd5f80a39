"""The robot side of the command interface: commands, watchdog, workspace clip, IK ticks.

:class:`ArmController` keeps the newest command (a fingertip pose, a fingertip twist or a joint
target) and, at every IK tick, turns it into joint position and velocity targets for the arm's
actuators plus a gripper width. When the newest command is older than the watchdog timeout (or
there has been none) the arm comes to a controlled stop (joint targets decelerate at the
acceleration limits) and holds still.

A pose command is approached along a straight line over the time since the previous command,
at most ``pose_blend_s`` (one 5 Hz control period by default): a stream of pose commands becomes
a smooth motion that reaches each commanded pose when the next one is due. Every target is
clipped to the workspace box and moves at most ``max_speed`` (m/s) and ``max_angular_speed``
(rad/s); every IK step respects the joint speed and acceleration limits. The commanded gripper
width is approached at ``gripper_speed`` (0.1 m/s, as a real Panda hand).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from moka_rt.sim import panda
from moka_rt.sim.ik import DifferentialIK
from moka_rt.sim.poses import quat_angle, quat_from_rotvec, quat_multiply, slerp

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorkspaceBox:
    """Axis-aligned box (world frame, metres) that fingertip targets are clipped to."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]

    def __post_init__(self) -> None:
        if any(lo >= hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise ValueError(
                f"workspace box needs low < high per axis, got {self.low}, {self.high}"
            )

    def clip(self, position: np.ndarray) -> np.ndarray:
        return np.clip(position, self.low, self.high)


@dataclass(frozen=True)
class Command:
    """The newest command; ``mode`` is ``pose``, ``twist`` or ``joint``."""

    mode: str
    stamp_s: float
    gripper_width: float
    position: np.ndarray | None = None
    quaternion: np.ndarray | None = None
    linear: np.ndarray | None = None
    angular: np.ndarray | None = None
    joints: np.ndarray | None = None


class ArmController:
    """Command -> joint targets, at a fixed IK rate (the world calls :meth:`tick`)."""

    def __init__(
        self,
        ik: DifferentialIK,
        workspace: WorkspaceBox,
        *,
        watchdog_s: float = 0.5,
        pose_blend_s: float = 0.2,
        joint_speed_scale: float = 0.5,
        max_speed: float = 1.0,
        max_angular_speed: float = 2.5,
        gripper_speed: float = 0.1,
    ) -> None:
        self.ik = ik
        self.workspace = workspace
        self.watchdog_s = watchdog_s
        self.pose_blend_s = pose_blend_s
        self.joint_speed_scale = joint_speed_scale
        self.max_speed = max_speed
        self.max_angular_speed = max_angular_speed
        self.gripper_speed = gripper_speed
        self.reset(panda.NEUTRAL_Q, panda.MAX_GRIPPER_WIDTH)

    def reset(self, q: np.ndarray, gripper_width: float) -> None:
        """Forget every command; hold ``q`` with the gripper at ``gripper_width``."""
        self.command: Command | None = None
        self.q_target = np.array(q, dtype=float)
        self.dq_target = np.zeros(7)
        self.gripper_width = float(gripper_width)
        self.holding = True
        self._pose_target: tuple[np.ndarray, np.ndarray] | None = None
        self._blend_from: tuple[np.ndarray, np.ndarray] | None = None
        self._blend_start = 0.0
        self._blend_s = self.pose_blend_s
        self._last_submit = -np.inf
        self._clipping = False

    def submit(self, command: Command, now: float) -> None:
        """Make ``command`` the newest one (latest wins)."""
        previous = self.command
        if command.position is not None:
            clipped = self.workspace.clip(command.position)
            outside = not np.allclose(clipped, command.position)
            # Warn when targets start leaving the box, not for every command of a stream.
            if outside and not self._clipping:
                logger.warning(
                    "pose target %s is outside the workspace box %s..%s; clipped to %s",
                    np.round(command.position, 3).tolist(),
                    self.workspace.low,
                    self.workspace.high,
                    np.round(clipped, 3).tolist(),
                )
            self._clipping = outside
            command = Command(
                mode=command.mode,
                stamp_s=command.stamp_s,
                gripper_width=command.gripper_width,
                position=clipped,
                quaternion=np.asarray(command.quaternion, dtype=float)
                / np.linalg.norm(command.quaternion),
            )
        if command.mode == "pose":
            self._blend_from = self._pose_target
            # A stream of pose commands is blended over its own period (at most pose_blend_s).
            self._blend_s = min(self.pose_blend_s, now - self._last_submit)
            if previous is None or previous.mode != "pose" or self.holding:
                self._blend_from = self.ik.forward(self.q_target)
                self._blend_s = self.pose_blend_s
            self._blend_start = now
        elif command.mode == "twist" and (
            previous is None or previous.mode == "joint" or self.holding
        ):
            self._pose_target = self.ik.forward(self.q_target)
        self._last_submit = now
        self.command = command

    def is_stale(self, now: float) -> bool:
        return self.command is None or now - self.command.stamp_s > self.watchdog_s

    def tick(self, now: float, dt: float) -> None:
        """Advance the joint targets by one IK step of ``dt`` seconds at time ``now``."""
        previous_q = self.q_target
        if self.is_stale(now):
            if not self.holding:
                logger.info(
                    "newest command is older than %.2f s: holding position", self.watchdog_s
                )
                self.holding = True
                self._pose_target = None
            # A controlled stop: the joint targets slow down at the acceleration limits.
            slower = np.abs(self.dq_target) - self.ik.acceleration_limits * dt
            self.dq_target = np.sign(self.dq_target) * np.maximum(slower, 0.0)
            self.q_target = previous_q + self.dq_target * dt
            return
        self.holding = False
        command = self.command
        assert command is not None
        goal_width = float(np.clip(command.gripper_width, 0.0, panda.MAX_GRIPPER_WIDTH))
        # Fingers move at most gripper_speed: fast fingers tunnel through thin parts.
        self.gripper_width += float(
            np.clip(
                goal_width - self.gripper_width, -self.gripper_speed * dt, self.gripper_speed * dt
            )
        )
        if command.mode == "joint":
            limit = panda.VELOCITY_LIMITS * self.joint_speed_scale * dt
            self.q_target = previous_q + np.clip(command.joints - previous_q, -limit, limit)
        else:
            position, quaternion = self._cartesian_target(command, now, dt)
            self.q_target = self.ik.step(previous_q, self.dq_target, position, quaternion, dt)
        self.dq_target = (self.q_target - previous_q) / dt

    def _cartesian_target(
        self, command: Command, now: float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        if command.mode == "pose":
            fraction = 1.0
            if self._blend_from is not None and self._blend_s > 0:
                # The target of a tick at ``now`` is where to be one step later.
                fraction = min(1.0, (now + dt - self._blend_start) / self._blend_s)
            if self._blend_from is None or fraction >= 1.0:
                target = (command.position, command.quaternion)
            else:
                start_pos, start_quat = self._blend_from
                target = (
                    start_pos + fraction * (command.position - start_pos),
                    slerp(start_quat, command.quaternion, fraction),
                )
        else:
            assert self._pose_target is not None
            position, quaternion = self._pose_target
            target = (
                self.workspace.clip(position + np.asarray(command.linear) * dt),
                quat_multiply(quat_from_rotvec(np.asarray(command.angular) * dt), quaternion),
            )
        target = self._rate_limited(target, dt)
        self._pose_target = target
        return target

    def _rate_limited(
        self, target: tuple[np.ndarray, np.ndarray], dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``target``, or the pose ``max_speed`` / ``max_angular_speed`` allow towards it."""
        previous = self._pose_target or self.ik.forward(self.q_target)
        offset = target[0] - previous[0]
        distance = float(np.linalg.norm(offset))
        position = target[0]
        if distance > self.max_speed * dt:
            position = previous[0] + offset * (self.max_speed * dt / distance)
        angle = quat_angle(previous[1], target[1])
        quaternion = target[1]
        if angle > self.max_angular_speed * dt:
            quaternion = slerp(previous[1], target[1], self.max_angular_speed * dt / angle)
        return position, quaternion
