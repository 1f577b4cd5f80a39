"""The 5 Hz executor against simple simulated arms: it succeeds when tracking is good (even
with lag), and each failure detection fires with its own reason."""

from __future__ import annotations

import numpy as np
import pytest

from moka_rt.grasping import Grasp
from moka_rt.motion import (
    Affordance3D,
    ExecutionStatus,
    MotionExecutor,
    PathPose,
    TrackingConfig,
    plan_path,
    plan_trajectory,
)

PERIOD = 0.2
START = PathPose(np.array([0.3, 0.0, 0.45]), 0.0, 0.08, "neutral")


def _trajectory():
    aff = Affordance3D(
        grasp=np.array([0.5, 0.1, 0.02]),
        function=np.array([0.5, 0.3, 0.0]),
        target=np.array([0.65, -0.05, 0.01]),
        pre_contact=np.array([0.55, -0.05, 0.01]),
        post_contact=np.array([0.75, -0.05, 0.02]),
        target_angle="left",
    )
    grasp = Grasp(position=np.array([0.5, 0.1, 0.01]), yaw=0.3, width=0.02)
    return plan_trajectory(plan_path(aff, grasp, safe_z=0.25), start=START)


class Arm:
    """A first-order arm: each tick it closes ``gain`` of the gap to the last command (one
    tick of latency); ``wall_x`` blocks it beyond an x; from ``push_at`` seconds on it is
    pushed 5 cm sideways (still moving); the gripper closes onto an object of
    ``object_width`` (0: nothing between the jaws); its state stamp stops at
    ``freeze_stamp_at``."""

    def __init__(
        self, gain=0.7, wall_x=None, push_at=None, object_width=0.02, freeze_stamp_at=None
    ):
        self.position = START.position.copy()
        self.yaw = START.yaw
        self.width = START.gripper
        self.gain, self.wall_x, self.push_at = gain, wall_x, push_at
        self.object_width = object_width
        self.freeze_stamp_at = freeze_stamp_at
        self.stamp = 0.0

    def advance(self, now, command):
        self.position = self.position + self.gain * (command.position - self.position)
        self.yaw += self.gain * (command.yaw - self.yaw)
        if self.wall_x is not None:
            self.position[0] = min(self.position[0], self.wall_x)
        if self.push_at is not None and now >= self.push_at:
            self.position = command.position + np.array([0.0, 0.05, 0.0])
        self.width = max(command.gripper, self.object_width)
        if self.freeze_stamp_at is None or now < self.freeze_stamp_at:
            self.stamp = now


def _run(executor, arm, limit_s=120.0):
    now, steps = 0.0, []
    step = executor.step(now, arm.position, arm.yaw, arm.width, arm.stamp)
    steps.append(step)
    while not step.done and now < limit_s:
        arm.advance(now, step.command)
        now += PERIOD
        step = executor.step(now, arm.position, arm.yaw, arm.width, arm.stamp)
        steps.append(step)
    return steps


@pytest.mark.parametrize("gain", [0.9, 0.4])
def test_good_tracking_succeeds_even_with_lag(gain):
    trajectory = _trajectory()
    steps = _run(MotionExecutor(trajectory), Arm(gain=gain))
    assert steps[-1].status is ExecutionStatus.SUCCEEDED, steps[-1].reason
    assert steps[-1].progress == 1.0
    assert all(s.status is ExecutionStatus.RUNNING for s in steps[:-1])
    progress = [s.progress for s in steps]
    assert progress == sorted(progress)
    assert np.allclose(steps[-1].command.position, trajectory.final.position)
    elapsed = (len(steps) - 1) * PERIOD
    assert elapsed < trajectory.duration * (1.6 if gain < 0.5 else 1.2) + 1.0


def test_arm_pushed_off_the_path_is_a_tracking_error():
    steps = _run(MotionExecutor(_trajectory()), Arm(push_at=4.0))
    final = steps[-1]
    assert final.status is ExecutionStatus.TRACKING_ERROR, final.reason
    assert "5.0 cm and 0 deg off the commanded path for 1.0 s" in final.reason
    assert (len(steps) - 1) * PERIOD == pytest.approx(5.2, abs=0.21)
    assert final.progress < 1.0


def test_blocked_arm_is_a_stall():
    steps = _run(MotionExecutor(_trajectory()), Arm(wall_x=0.58))
    final = steps[-1]
    assert final.status is ExecutionStatus.STALLED, final.reason
    assert "cm from the command during target" in final.reason
    assert final.command.position[0] <= 0.58 + 1e-9  # hold where the arm is
    assert final.progress < 1.0


def test_arm_stopping_short_of_the_goal():
    trajectory = _trajectory()
    goal_x = trajectory.final.position[0]
    steps = _run(MotionExecutor(trajectory), Arm(wall_x=goal_x - 0.025))
    final = steps[-1]
    assert final.status is ExecutionStatus.STALLED, final.reason
    assert "2.5 cm from the command" in final.reason
    # Closer than the stall distance but outside the goal tolerance: the goal times out.
    steps = _run(MotionExecutor(trajectory), Arm(wall_x=goal_x - 0.012))
    final = steps[-1]
    assert final.status is ExecutionStatus.TRACKING_ERROR, final.reason
    assert final.reason.startswith("final pose not reached: 1.2 cm")


def test_old_robot_state_stops_the_motion():
    steps = _run(MotionExecutor(_trajectory()), Arm(freeze_stamp_at=3.0))
    final = steps[-1]
    assert final.status is ExecutionStatus.STALE_STATE
    assert "s old (limit 0.50 s)" in final.reason
    assert (len(steps) - 1) * PERIOD == pytest.approx(3.6, abs=0.21)


def test_jaws_closing_on_nothing_is_a_lost_grasp():
    steps = _run(MotionExecutor(_trajectory()), Arm(object_width=0.0))
    final = steps[-1]
    assert final.status is ExecutionStatus.GRASP_LOST
    assert final.reason.startswith("grasp lost")
    assert final.phase == "lift"
    assert final.command.gripper == 0.0  # keeps the gripper command, does not drop anything


def test_thresholds_are_configurable_and_cancel_holds():
    executor = MotionExecutor(_trajectory(), TrackingConfig(stale_state_s=5.0))
    steps = _run(executor, Arm(freeze_stamp_at=3.0), limit_s=4.0)
    assert not steps[-1].done
    arm_position = np.array([0.4, 0.0, 0.3])
    cancelled = executor.cancel(arm_position, 0.1)
    assert cancelled.status is ExecutionStatus.CANCELLED and cancelled.reason == "cancelled"
    assert np.allclose(cancelled.command.position, arm_position)
    assert executor.step(10.0, arm_position, 0.1, 0.08, 10.0) is cancelled
