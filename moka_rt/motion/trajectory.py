"""Jerk-limited timing of a path with ruckig: x, y, z and yaw as one 4-DoF problem.

Each path pose is reached from rest and left from rest (the community ruckig has no intermediate
waypoints, and stopping exactly at pre-contact, target and post-contact is what the affordance
asks for anyway). Phase synchronisation keeps every segment a straight line; a pose's
``max_speed`` caps the fingertip's speed along it. The gripper is a discrete step: it takes the
commanded opening of a pose when the motion towards that pose starts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from moka_rt.motion.errors import TrajectoryError
from moka_rt.motion.path import PathPose, Phase
from moka_rt.motion.pose import nearest_equivalent

Axes = tuple[float, float, float, float]
"""Per-axis values for x, y, z (metres) and yaw (radians)."""


@dataclass(frozen=True)
class MotionLimits:
    """Per-axis kinematic limits (x, y, z in m/s, m/s^2, m/s^3; yaw in rad/s, ...)."""

    max_velocity: Axes = (0.25, 0.25, 0.25, 1.0)
    max_acceleration: Axes = (1.0, 1.0, 1.0, 3.0)
    max_jerk: Axes = (5.0, 5.0, 5.0, 15.0)

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "max_jerk"):
            values = getattr(self, name)
            if len(values) != 4 or not all(v > 0 and math.isfinite(v) for v in values):
                raise TrajectoryError(f"{name} must be 4 positive numbers (x, y, z, yaw): {values}")


@dataclass(frozen=True, eq=False)
class PoseSample:
    """The trajectory at one instant: the pose command and where it is in the path."""

    time_s: float
    position: np.ndarray
    yaw: float
    gripper: float
    velocity: np.ndarray
    """(vx, vy, vz, yaw rate)."""
    phase: Phase
    """Phase of the pose being approached (or held)."""
    index: int
    """Index of that pose in the path."""
    holding: bool
    """Whether the gripper should be holding a grasped object now."""


@dataclass(frozen=True, eq=False)
class _Segment:
    start_s: float
    motion_s: float
    hold_s: float
    goal: PathPose
    holding: bool
    ruckig: Trajectory | None

    @property
    def end_s(self) -> float:
        return self.start_s + self.motion_s + self.hold_s


class PoseTrajectory:
    """A timed path; build it with :func:`plan_trajectory`."""

    def __init__(self, segments: list[_Segment], start: PathPose) -> None:
        self._segments = segments
        self._start = start
        self.path = [s.goal for s in segments]

    @property
    def duration(self) -> float:
        """Total time (s), holds included."""
        return self._segments[-1].end_s if self._segments else 0.0

    @property
    def arrival_times(self) -> list[float]:
        """When each path pose is reached (before its settle time)."""
        return [s.start_s + s.motion_s for s in self._segments]

    @property
    def final(self) -> PathPose:
        """The last path pose (the start when the path is empty)."""
        return self._segments[-1].goal if self._segments else self._start

    def sample(self, t: float) -> PoseSample:
        """The commanded pose at time ``t`` (clamped to [0, duration])."""
        if not self._segments:
            p = self._start
            return PoseSample(0.0, p.position, p.yaw, p.gripper, np.zeros(4), p.phase, 0, False)
        t = min(max(t, 0.0), self.duration)
        index = min(
            np.searchsorted([s.end_s for s in self._segments], t, side="right"),
            len(self._segments) - 1,
        )
        seg = self._segments[index]
        local = t - seg.start_s
        if seg.ruckig is None or local >= seg.motion_s:
            state = np.array([*seg.goal.position, seg.goal.yaw])
            velocity = np.zeros(4)
        else:
            position, vel, _ = seg.ruckig.at_time(local)
            state, velocity = np.array(position), np.array(vel)
        return PoseSample(
            t,
            state[:3],
            float(state[3]),
            seg.goal.gripper,
            velocity,
            seg.goal.phase,
            int(index),
            seg.holding,
        )


def plan_trajectory(
    path: Sequence[PathPose], limits: MotionLimits | None = None, start: PathPose | None = None
) -> PoseTrajectory:
    """Time ``path`` from ``start`` (the robot's current pose; default: the first path pose)
    within ``limits``. Raises :class:`TrajectoryError` when ruckig finds no trajectory.

    The start's yaw is taken modulo a full turn, closest to the first pose's yaw.
    """
    limits = limits or MotionLimits()
    if not path:
        raise TrajectoryError("cannot time an empty path")
    start = start or path[0]
    segments: list[_Segment] = []
    # A measured yaw may be wrapped differently from the plan's: turn the short way to it.
    current = np.array([*start.position, nearest_equivalent(start.yaw, path[0].yaw)])
    holding = False
    t = 0.0
    for index, goal in enumerate(path):
        target = np.array([*goal.position, goal.yaw])
        motion_s, ruckig = _time_segment(current, target, goal.max_speed, limits, index)
        if goal.phase is Phase.RELEASE or goal.gripper > path[max(index - 1, 0)].gripper + 1e-4:
            holding = False
        segments.append(_Segment(t, motion_s, goal.settle_s, goal, holding, ruckig))
        if goal.phase is Phase.CLOSE:
            holding = True  # from the end of the close's settle time on
        t += motion_s + goal.settle_s
        current = target
    return PoseTrajectory(segments, start)


def _time_segment(
    current: np.ndarray,
    target: np.ndarray,
    max_speed: float | None,
    limits: MotionLimits,
    index: int,
) -> tuple[float, Trajectory | None]:
    delta = target - current
    if np.all(np.abs(delta) < 1e-9):
        return 0.0, None
    velocity = np.array(limits.max_velocity, dtype=float)
    distance = float(np.linalg.norm(delta[:3]))
    if max_speed is not None and distance > 1e-9:
        # With phase synchronisation the axes move in proportion: capping each axis at its
        # share of max_speed caps the fingertip's speed along the line.
        share = np.abs(delta[:3]) / distance * max_speed
        velocity[:3] = np.minimum(velocity[:3], np.maximum(share, 1e-6))
    inp = InputParameter(4)
    inp.current_position = current.tolist()
    inp.target_position = target.tolist()
    inp.current_velocity = inp.target_velocity = [0.0] * 4
    inp.current_acceleration = inp.target_acceleration = [0.0] * 4
    inp.max_velocity = velocity.tolist()
    inp.max_acceleration = list(limits.max_acceleration)
    inp.max_jerk = list(limits.max_jerk)
    inp.synchronization = Synchronization.Phase
    trajectory = Trajectory(4)
    result = Ruckig(4).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(
            f"ruckig failed ({result}) on segment {index} from {current.round(4).tolist()} to "
            f"{target.round(4).tolist()} with limits {limits}"
        )
    return float(trajectory.duration), trajectory


def sample_commands(trajectory: PoseTrajectory, period_s: float = 0.2) -> list[PoseSample]:
    """The pose command stream at ``period_s`` (0.2 s: the 5 Hz loop), ending exactly at the
    final pose."""
    if period_s <= 0:
        raise TrajectoryError(f"period_s must be positive, got {period_s}")
    count = math.ceil(trajectory.duration / period_s - 1e-9)
    times = [min(k * period_s, trajectory.duration) for k in range(count + 1)]
    return [trajectory.sample(t) for t in times]
