"""The pure core of the 5 Hz controller: follow a trajectory and detect execution failures.

:class:`MotionExecutor` is stepped once per control period with the newest robot state and
returns the pose command to send, or a terminal status with a reason. The trajectory's clock
only advances while the robot keeps up (within ``lag_distance`` of the last command), so a slow
arm is waited for instead of being left behind. A robot that trails the moving command along
the path is on track: deviation is measured from the polyline of the commands sent in the last
``tracking_window_s``, not from the newest command alone. Failures:

- tracking error: the fingertip deviating more than ``tracking_error`` from the recent commands
  (or its yaw more than ``yaw_tracking_error``) for longer than ``tracking_error_s``, or the
  final pose not reached within ``goal_timeout_s`` after the trajectory ends;
- stall: the fingertip moved less than ``stall_motion`` in ``stall_window_s`` while more than
  ``stall_distance`` from the command (blocked, but below the tracking threshold);
- stale state: the robot state older than ``stale_state_s`` (stop: nothing known is current);
- grasp lost: while an object should be held, the gripper closed below ``grasp_lost_width`` for
  ``grasp_lost_s`` (the jaws met: nothing between them).

The actor that wraps it sends ``command`` while the status is ``RUNNING`` and the hold command
of a terminal step (the measured pose, gripper unchanged) when it ends.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from moka_rt.motion.pose import wrap_angle
from moka_rt.motion.trajectory import PoseSample, PoseTrajectory


class ExecutionStatus(StrEnum):
    """How a motion stands; every value but ``RUNNING`` is terminal."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    TRACKING_ERROR = "tracking_error"
    STALLED = "stalled"
    STALE_STATE = "stale_state"
    GRASP_LOST = "grasp_lost"
    CANCELLED = "cancelled"


_Failure = tuple[ExecutionStatus, str]

FREE_SPACE_PHASES = frozenset({"pre_grasp", "transport", "lift", "retreat", "neutral"})
"""Phases with nothing in contact, where only the fingertip position is tracked strictly."""


@dataclass(frozen=True)
class TrackingConfig:
    """Thresholds of :class:`MotionExecutor` (metres, radians, seconds)."""

    lag_distance: float = 0.06
    """The trajectory clock pauses while the fingertip is farther than this from the command
    (more than one 5 Hz step at 0.25 m/s)."""
    lag_yaw: float = 0.4
    tracking_window_s: float = 1.0
    tracking_error: float = 0.04
    yaw_tracking_error: float = 0.5
    tracking_error_s: float = 1.0
    stall_distance: float = 0.015
    stall_motion: float = 0.003
    stall_window_s: float = 2.0
    stale_state_s: float = 0.5
    grasp_lost_width: float = 0.004
    grasp_lost_s: float = 0.4
    goal_tolerance: float = 0.01
    goal_yaw_tolerance: float = 0.05
    goal_timeout_s: float = 3.0


@dataclass(frozen=True, eq=False)
class PoseCommand:
    """What to send to the robot: fingertip position, hand yaw, gripper opening."""

    position: np.ndarray
    yaw: float
    gripper: float


@dataclass(frozen=True, eq=False)
class ExecutorStep:
    """The outcome of one control tick."""

    status: ExecutionStatus
    command: PoseCommand
    """Send this; on a terminal status it holds the robot where it is."""
    progress: float
    """Fraction of the trajectory's time done, 0..1."""
    phase: str
    reason: str = ""
    """Why the motion ended, with the figures; "" while running."""

    @property
    def done(self) -> bool:
        return self.status is not ExecutionStatus.RUNNING


class MotionExecutor:
    """Steps a :class:`PoseTrajectory` against measured robot states."""

    def __init__(self, trajectory: PoseTrajectory, config: TrackingConfig | None = None) -> None:
        self.trajectory = trajectory
        self.config = config or TrackingConfig()
        self._clock: float | None = None
        self._tau = 0.0
        self._command = trajectory.sample(0.0)
        self._error_since: float | None = None
        self._empty_since: float | None = None
        self._ended_at: float | None = None
        self._recent: deque[tuple[float, np.ndarray]] = deque()
        self._sent: deque[tuple[float, np.ndarray, float]] = deque()
        self._result: ExecutorStep | None = None

    @property
    def result(self) -> ExecutorStep | None:
        """The terminal step once the motion has ended, else ``None``."""
        return self._result

    def cancel(self, position: np.ndarray, yaw: float, reason: str = "cancelled") -> ExecutorStep:
        """End the motion now, holding at the measured ``position``/``yaw``."""
        if self._result is None:
            self._result = self._end(ExecutionStatus.CANCELLED, reason, position, yaw)
        return self._result

    def step(
        self,
        now_s: float,
        position: np.ndarray,
        yaw: float,
        gripper_width: float,
        state_stamp_s: float,
    ) -> ExecutorStep:
        """One control tick at runtime ``now_s`` with the newest robot state (fingertip
        ``position``, hand ``yaw``, measured ``gripper_width``, stamped ``state_stamp_s``)."""
        if self._result is not None:
            return self._result
        cfg = self.config
        position = np.asarray(position, dtype=float)
        age = now_s - state_stamp_s
        if age > cfg.stale_state_s:
            return self._finish(
                ExecutionStatus.STALE_STATE,
                f"robot state is {age:.2f} s old (limit {cfg.stale_state_s:.2f} s): stopping",
                position,
                yaw,
            )
        dt = 0.0 if self._clock is None else max(0.0, now_s - self._clock)
        self._clock = now_s
        lag = float(np.linalg.norm(self._command.position - position))
        if lag <= cfg.lag_distance and abs(wrap_angle(self._command.yaw - yaw)) <= cfg.lag_yaw:
            self._tau = min(self._tau + dt, self.trajectory.duration)
        self._sent.append((now_s, self._command.position, self._command.yaw))
        while now_s - self._sent[0][0] > cfg.tracking_window_s:
            self._sent.popleft()
        deviation = _distance_to_polyline(position, np.array([p for _, p, _ in self._sent]))
        yaw_deviation = min(abs(wrap_angle(y - yaw)) for _, _, y in self._sent)
        if str(self._command.phase) in FREE_SPACE_PHASES:
            # Away from contact a wrist that turns slower than planned harms nothing.
            yaw_deviation = 0.0
        failure = (
            self._check_tracking(now_s, deviation, yaw_deviation)
            or self._check_stall(now_s, position, lag)
            or self._check_grasp(now_s, gripper_width)
        )
        if failure:
            return self._finish(*failure, position, yaw)
        self._command = self.trajectory.sample(self._tau)
        if self._tau >= self.trajectory.duration:
            outcome = self._check_goal(now_s, position, yaw)
            if outcome:
                return self._finish(*outcome, position, yaw)
        return ExecutorStep(
            ExecutionStatus.RUNNING,
            self._as_command(self._command),
            self.progress,
            self._command.phase,
        )

    @property
    def progress(self) -> float:
        duration = self.trajectory.duration
        return 1.0 if duration <= 0 else min(1.0, self._tau / duration)

    def _check_tracking(self, now: float, error: float, yaw_error: float) -> _Failure | None:
        cfg = self.config
        if error <= cfg.tracking_error and yaw_error <= cfg.yaw_tracking_error:
            self._error_since = None
            return None
        if self._error_since is None:
            self._error_since = now
        if now - self._error_since < cfg.tracking_error_s:
            return None
        return (
            ExecutionStatus.TRACKING_ERROR,
            f"fingertip {error * 100:.1f} cm and {math.degrees(yaw_error):.0f} deg off the "
            f"commanded path for {now - self._error_since:.1f} s during {self._command.phase} "
            f"(limits {cfg.tracking_error * 100:.1f} cm, "
            f"{math.degrees(cfg.yaw_tracking_error):.0f} deg, {cfg.tracking_error_s:.1f} s)",
        )

    def _check_stall(self, now: float, position: np.ndarray, error: float) -> _Failure | None:
        cfg = self.config
        self._recent.append((now, position))
        while len(self._recent) > 1 and now - self._recent[1][0] >= cfg.stall_window_s:
            self._recent.popleft()
        span = now - self._recent[0][0]
        if error <= cfg.stall_distance or span < cfg.stall_window_s:
            return None
        points = np.array([p for _, p in self._recent])
        moved = float(np.linalg.norm(points - points[0], axis=1).max())
        if moved >= cfg.stall_motion:
            return None
        return (
            ExecutionStatus.STALLED,
            f"fingertip moved {moved * 1000:.1f} mm in {span:.1f} s while "
            f"{error * 100:.1f} cm from the command during {self._command.phase} "
            f"(limits {cfg.stall_motion * 1000:.1f} mm, {cfg.stall_distance * 100:.1f} cm)",
        )

    def _check_grasp(self, now: float, gripper_width: float) -> _Failure | None:
        cfg = self.config
        if not self._command.holding or gripper_width >= cfg.grasp_lost_width:
            self._empty_since = None
            return None
        if self._empty_since is None:
            self._empty_since = now
        if now - self._empty_since < cfg.grasp_lost_s:
            return None
        return (
            ExecutionStatus.GRASP_LOST,
            f"grasp lost: the gripper closed to {gripper_width * 1000:.1f} mm (below "
            f"{cfg.grasp_lost_width * 1000:.1f} mm) during {self._command.phase}: nothing held",
        )

    def _check_goal(self, now: float, position: np.ndarray, yaw: float) -> _Failure | None:
        cfg = self.config
        final = self.trajectory.final
        distance = float(np.linalg.norm(final.position - position))
        yaw_error = abs(wrap_angle(final.yaw - yaw))
        if distance <= cfg.goal_tolerance and yaw_error <= cfg.goal_yaw_tolerance:
            return ExecutionStatus.SUCCEEDED, (
                f"reached the final pose within {distance * 1000:.1f} mm, "
                f"{math.degrees(yaw_error):.1f} deg"
            )
        if self._ended_at is None:
            self._ended_at = now
        if now - self._ended_at < cfg.goal_timeout_s:
            return None
        return ExecutionStatus.TRACKING_ERROR, (
            f"final pose not reached: {distance * 100:.1f} cm and "
            f"{math.degrees(yaw_error):.0f} deg away {now - self._ended_at:.1f} s after the "
            f"trajectory ended (tolerance {cfg.goal_tolerance * 100:.1f} cm)"
        )

    def _finish(
        self, status: ExecutionStatus, reason: str, position: np.ndarray, yaw: float
    ) -> ExecutorStep:
        self._result = self._end(status, reason, position, yaw)
        return self._result

    def _end(
        self, status: ExecutionStatus, reason: str, position: np.ndarray, yaw: float
    ) -> ExecutorStep:
        if status is ExecutionStatus.SUCCEEDED:
            hold = self._as_command(self._command)
        else:
            hold = PoseCommand(np.asarray(position, dtype=float), float(yaw), self._command.gripper)
        return ExecutorStep(status, hold, self.progress, self._command.phase, reason)

    @staticmethod
    def _as_command(sample: PoseSample) -> PoseCommand:
        return PoseCommand(sample.position, sample.yaw, sample.gripper)


def _distance_to_polyline(point: np.ndarray, vertices: np.ndarray) -> float:
    """Distance from ``point`` to the polyline through ``vertices`` (n, 3), n >= 1."""
    if len(vertices) == 1:
        return float(np.linalg.norm(point - vertices[0]))
    a, b = vertices[:-1], vertices[1:]
    ab = b - a
    t = np.clip(np.sum((point - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - point, axis=1).min())
