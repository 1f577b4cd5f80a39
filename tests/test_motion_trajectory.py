"""Jerk-limited trajectories: limits hold at sampled points, every path pose is passed, the
final pose is reached, the gripper steps at waypoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moka_rt.grasping import Grasp
from moka_rt.motion import (
    Affordance3D,
    MotionLimits,
    PathPose,
    TrajectoryError,
    plan_path,
    plan_trajectory,
    sample_commands,
)

LIMITS = MotionLimits(
    max_velocity=(0.25, 0.2, 0.15, 1.0),
    max_acceleration=(1.0, 0.8, 0.6, 2.0),
    max_jerk=(5.0, 4.0, 3.0, 10.0),
)


def _path() -> list[PathPose]:
    aff = Affordance3D(
        grasp=np.array([0.5, 0.1, 0.02]),
        function=np.array([0.5, 0.3, 0.0]),
        target=np.array([0.65, -0.05, 0.01]),
        pre_contact=np.array([0.55, -0.05, 0.01]),
        post_contact=np.array([0.75, -0.05, 0.02]),
        target_angle="left",
    )
    grasp = Grasp(position=np.array([0.5, 0.1, 0.01]), yaw=0.3, width=0.02)
    return plan_path(aff, grasp, safe_z=0.25)


START = PathPose(np.array([0.3, 0.0, 0.45]), 0.0, 0.08, "neutral")


def _states(trajectory, dt):
    times = np.arange(0.0, trajectory.duration, dt)
    samples = [trajectory.sample(t) for t in times]
    states = np.array([[*s.position, s.yaw] for s in samples])
    return samples, states


def test_limits_hold_by_finite_differences():
    trajectory = plan_trajectory(_path(), LIMITS, start=START)
    dt = 0.002
    samples, states = _states(trajectory, dt)
    velocity = np.diff(states, axis=0) / dt
    reported = np.array([s.velocity for s in samples])
    acceleration = np.diff(reported, axis=0) / dt
    jerk = np.diff(acceleration, axis=0) / dt
    slack = 1.02
    assert np.all(np.abs(velocity) <= np.array(LIMITS.max_velocity) * slack)
    assert np.all(np.abs(acceleration) <= np.array(LIMITS.max_acceleration) * slack)
    # Jerk is piecewise constant; a finite difference straddling a switch can only average it.
    assert np.all(np.abs(jerk) <= np.array(LIMITS.max_jerk) * slack)
    assert np.abs(velocity).max(axis=0)[0] > 0.5 * LIMITS.max_velocity[0]  # limits are used


def test_passes_every_path_pose_and_ends_on_the_last():
    path = _path()
    trajectory = plan_trajectory(path, LIMITS, start=START)
    assert len(trajectory.arrival_times) == len(path)
    begin = 0.0
    for pose, t in zip(path, trajectory.arrival_times, strict=True):
        sample = trajectory.sample(t)
        assert np.linalg.norm(sample.position - pose.position) < 1e-6
        assert sample.yaw == pytest.approx(pose.yaw, abs=1e-6)
        end = t + pose.settle_s
        assert end > begin, "every pose takes time to reach or holds"
        during = trajectory.sample(0.5 * (begin + end))
        assert during.phase == pose.phase and during.gripper == pose.gripper
        begin = end
    end = trajectory.sample(trajectory.duration + 5.0)
    assert np.allclose(end.position, path[-1].position) and np.allclose(end.velocity, 0.0)


def test_segments_are_straight_lines():
    path = _path()
    trajectory = plan_trajectory(path, LIMITS, start=START)
    starts = [START, *path[:-1]]
    arrivals = trajectory.arrival_times
    for k, (a, b) in enumerate(zip(starts, path, strict=True)):
        line = b.position - a.position
        if np.linalg.norm(line) < 1e-6:
            continue
        begin = arrivals[k - 1] + path[k - 1].settle_s if k else 0.0
        for t in np.linspace(begin, arrivals[k], 7):
            offset = trajectory.sample(t).position - a.position
            off_line = np.linalg.norm(np.cross(offset, line)) / np.linalg.norm(line)
            assert off_line < 1e-4, f"segment {k} ({b.phase}) bends by {off_line:.2e} m"


def test_max_speed_of_a_pose_caps_the_fingertip_speed():
    path = _path()
    trajectory = plan_trajectory(path, LIMITS, start=START)
    descend = next(k for k, p in enumerate(path) if p.phase == "descend")
    t0 = trajectory.arrival_times[descend - 1] + path[descend - 1].settle_s
    for t in np.linspace(t0, trajectory.arrival_times[descend], 50):
        speed = np.linalg.norm(trajectory.sample(t).velocity[:3])
        assert speed <= path[descend].max_speed * 1.001


def test_gripper_steps_when_the_motion_to_a_pose_starts_and_holding_after_close():
    path = _path()
    trajectory = plan_trajectory(path, LIMITS, start=START)
    index = {p.phase: k for k, p in enumerate(path)}
    arrivals = trajectory.arrival_times
    mid_close = arrivals[index["close"]] + 0.5 * path[index["close"]].settle_s
    assert trajectory.sample(mid_close).gripper == 0.0
    assert not trajectory.sample(mid_close).holding
    assert trajectory.sample(arrivals[index["descend"]] - 0.05).gripper == path[0].gripper
    assert trajectory.sample(arrivals[index["lift"]] - 0.05).holding
    assert trajectory.sample(arrivals[index["target"]]).holding
    assert not trajectory.sample(arrivals[index["release"]]).holding
    assert trajectory.sample(arrivals[index["release"]]).gripper == path[index["release"]].gripper
    assert path[index["release"]].gripper > 0.0


def test_command_stream_at_5_hz_ends_on_the_final_pose():
    trajectory = plan_trajectory(_path(), LIMITS, start=START)
    commands = sample_commands(trajectory, 0.2)
    times = [c.time_s for c in commands]
    assert times[0] == 0.0 and times[-1] == pytest.approx(trajectory.duration)
    assert np.allclose(np.diff(times)[:-1], 0.2)
    assert len(commands) == math.ceil(trajectory.duration / 0.2) + 1
    assert np.allclose(commands[-1].position, trajectory.final.position)
    assert np.allclose(commands[0].position, START.position)


def test_invalid_limits_and_paths_are_rejected():
    with pytest.raises(TrajectoryError, match="max_jerk"):
        MotionLimits(max_jerk=(1.0, 1.0, 0.0, 1.0))
    with pytest.raises(TrajectoryError, match="empty path"):
        plan_trajectory([])
    with pytest.raises(TrajectoryError, match="period_s"):
        sample_commands(plan_trajectory(_path()), 0.0)


def test_a_wrapped_start_yaw_turns_the_short_way():
    path = [PathPose(np.array([0.5, 0.0, 0.3]), 3.0, 0.08, "transport")]
    start = PathPose(np.array([0.5, 0.0, 0.3]), -3.1, 0.08, "neutral")  # 0.18 rad away
    trajectory = plan_trajectory(path, LIMITS, start=start)
    assert trajectory.duration < 1.0
    yaws = [trajectory.sample(t).yaw for t in np.linspace(0, trajectory.duration, 20)]
    assert min(yaws) > 2.9 and yaws[-1] == pytest.approx(3.0)
