"""The ``controller`` actor: the 5 Hz control loop.

Every tick, on absolute deadlines of the runtime clock, it reads the newest ``robot/state`` and
publishes one ``robot/command``: the active motion's next pose, the neutral joint pose, or a hold
of the last target. Motions arrive as goals (``execute``: a path, timed with ruckig and tracked
by :class:`moka_rt.motion.tracking.MotionExecutor`; ``neutral``), report progress, end with a
:class:`msgs.MotionResult` and can be cancelled, which holds the arm where it is. Tick lateness
is published as a metric. It runs in its own process so nothing else can delay its ticks.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import time
from dataclasses import dataclass
from typing import Annotated

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.motion import tracking, trajectory
from moka_rt.motion.path import PathPlanningError, PathPose, Phase
from moka_rt.motion.pose import top_down_quaternion, yaw_from_quaternion
from moka_rt.motion.wire import path_from_msgs, pose_hold
from moka_rt.runtime import Actor, GoalContext, LockstepClock

SWITCH_INTERVAL_S = 0.0005
"""Python's GIL hand-over interval in the controller's process: a thread that holds the GIL
delays a tick by at most about this (the default is 5 ms)."""

NS = 1_000_000_000
PANDA_NEUTRAL = [0.0, -1.45, 0.0, -2.75, 0.0, 2.9, 0.7853981633974483]


class ControllerConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    period_ms: Annotated[int, msgspec.Meta(gt=0)] = 200
    """Control period: 200 ms is the 5 Hz loop."""
    neutral_joints: list[float] = msgspec.field(default_factory=lambda: list(PANDA_NEUTRAL))
    """Joint pose that keeps the arm out of the top camera's view."""
    neutral_tolerance: float = 0.02
    """Joint error (rad) at which the neutral pose counts as reached."""
    neutral_timeout_s: float = 15.0
    state_timeout_s: float = 0.5
    """A robot state older than this stops a tracked motion (the neutral move, open loop in
    joint space, waits for a fresh one until its deadline)."""
    max_velocity: list[float] = msgspec.field(default_factory=lambda: [0.25, 0.25, 0.25, 1.0])
    """Fingertip x, y, z (m/s) and yaw (rad/s) limits of the trajectories."""
    max_acceleration: list[float] = msgspec.field(default_factory=lambda: [1.0, 1.0, 1.0, 3.0])
    max_jerk: list[float] = msgspec.field(default_factory=lambda: [5.0, 5.0, 5.0, 15.0])
    lockstep_idle_speed: Annotated[float, msgspec.Meta(ge=0)] = 1.0
    """In lockstep, a tick with no motion to follow comes at most this many times faster than
    real time (0: as fast as the CPU allows, as a motion's ticks do). The world then stands by
    while the runtime perceives and plans, instead of spending the CPU on physics that holds the
    arm still; a goal arriving ends the wait at once. Keep the gap (period / speed) below the
    sim's ``barrier_timeout_s``, or the world steps on without the command."""


@dataclass
class _Motion:
    """The motion a goal is waiting on."""

    kind: str
    done: asyncio.Future[msgs.MotionResult]
    goal: GoalContext
    started_s: float
    executor: object | None = None
    joints: list[float] | None = None
    gripper: float = 0.08
    deadline_s: float = 0.0
    settled_ticks: int = 0
    """Consecutive ticks at the neutral pose with every joint slow (a swing through zero
    speed is one tick, not rest)."""


class ControllerActor(Actor[ControllerConfig]):
    Config = ControllerConfig

    async def setup(self) -> None:
        import sys

        sys.setswitchinterval(SWITCH_INTERVAL_S)
        cfg = self.config
        self.limits = trajectory.MotionLimits(
            max_velocity=tuple(cfg.max_velocity),
            max_acceleration=tuple(cfg.max_acceleration),
            max_jerk=tuple(cfg.max_jerk),
        )
        self.states = self.ctx.subscribe("robot/state", msgs.RobotState)
        self.motion: _Motion | None = None
        self._ticked = asyncio.Event()
        self._wake = asyncio.Event()
        """A goal arrived: an idle tick waiting out its pace comes now."""
        self.hold: msgs.RobotCommand | None = None
        self._state_was_stale = False
        """No fresh robot state since the hold was set: re-anchor it on the next fresh one."""
        self.seq = 0
        self.ticks = 0
        self.missed = 0
        self._lateness: collections.deque[float] = collections.deque(maxlen=18000)
        self.ctx.serve_goal("execute", self.execute, msgs.ExecuteRequest)
        self.ctx.serve_goal("neutral", self.neutral, msgs.NeutralRequest)
        self.ctx.serve("reset_stats", self.reset_stats, msgs.Empty)

    async def reset_stats(self, _req: msgs.Empty) -> msgs.Empty:
        """Forget the tick-lateness figures so far (benchmarks measure from here)."""
        self._lateness.clear()
        self.ticks = self.missed = 0
        return msgs.Empty()

    # -- goals ---------------------------------------------------------------------------------

    async def execute(self, req: msgs.ExecuteRequest, goal: GoalContext) -> msgs.MotionResult:
        state = await self._fresh_state()
        try:
            path = path_from_msgs(req.path)
        except (PathPlanningError, ValueError) as exc:
            return msgs.MotionResult(status="planning_error", reason=f"bad path: {exc}")
        start = (
            PathPose(
                np.array(state.ee_position),
                yaw_from_quaternion(np.array(state.ee_quaternion)),
                state.gripper_width,
                path[0].phase,
            )
            if path
            else None
        )
        # Timing a path takes a millisecond or so: do it on the loop right after a tick, when
        # the next one is a whole period away (a worker thread would hold the GIL at tick time).
        self._wake.set()
        await self._ticked.wait()
        try:
            timed = trajectory.plan_trajectory(path, self.limits, start)
        except (trajectory.TrajectoryError, ValueError) as exc:
            return msgs.MotionResult(status="planning_error", reason=str(exc))
        executor = tracking.MotionExecutor(timed)
        self.ctx.event(
            "motion",
            f"executing {req.label or 'motion'}: {len(path)} poses, {timed.duration:.1f} s",
        )
        return await self._run_motion(
            _Motion("execute", self._future(), goal, self._now_s(), executor=executor)
        )

    async def neutral(self, req: msgs.NeutralRequest, goal: GoalContext) -> msgs.MotionResult:
        state = await self._fresh_state()
        gripper = (
            req.gripper
            if req.gripper >= 0
            else (self.hold.gripper if self.hold else state.gripper_width)
        )
        pos = np.array(state.ee_position)
        if req.safe_z > pos[2] + 0.01:
            yaw = yaw_from_quaternion(np.array(state.ee_quaternion))
            up = [PathPose(np.array([pos[0], pos[1], req.safe_z]), yaw, gripper, Phase.RETREAT)]
            start = PathPose(pos, yaw, gripper, Phase.RETREAT)
            timed = trajectory.plan_trajectory(up, self.limits, start)
            lifted = await self._run_motion(
                _Motion(
                    "execute",
                    self._future(),
                    goal,
                    self._now_s(),
                    executor=tracking.MotionExecutor(timed),
                )
            )
            if lifted.status != "succeeded":
                return lifted
        motion = _Motion(
            "neutral",
            self._future(),
            goal,
            self._now_s(),
            joints=list(self.config.neutral_joints),
            gripper=gripper,
            deadline_s=self._now_s() + self.config.neutral_timeout_s,
        )
        return await self._run_motion(motion)

    def _future(self) -> asyncio.Future[msgs.MotionResult]:
        return asyncio.get_running_loop().create_future()

    async def _run_motion(self, motion: _Motion) -> msgs.MotionResult:
        if self.motion is not None:
            self._end(msgs.MotionResult(status="cancelled", reason="replaced by a new motion"))
        self.motion = motion
        self._wake.set()
        try:
            result = await asyncio.shield(motion.done)
        except asyncio.CancelledError:
            if self.motion is motion:
                self._hold_here("cancelled")
                self.motion = None
            raise
        result.duration_s = self._now_s() - motion.started_s
        return result

    async def _fresh_state(self) -> msgs.RobotState:
        # Generous in wall time: in lockstep the first period can take a barrier timeout.
        deadline = time.monotonic() + max(5.0, 4 * self.config.state_timeout_s)
        while True:
            state = self.states.latest()
            if state is not None and self._age_s(state) <= self.config.state_timeout_s:
                return state
            if time.monotonic() > deadline:
                raise RuntimeError("no fresh robot/state: is the robot (or sim) running?")
            await asyncio.sleep(0.01)

    # -- the loop ------------------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.ctx.clock.now_ns() / NS

    def _age_s(self, state: msgs.RobotState) -> float:
        return (self.ctx.clock.now_ns() - state.stamp_ns) / NS

    async def run(self) -> None:
        clock = self.ctx.clock
        if isinstance(clock, LockstepClock):
            await clock.wait_started()
        period = self.config.period_ms * 1_000_000
        deadline = clock.now_ns()
        lockstep = isinstance(clock, LockstepClock)
        idle_gap_s = (
            period / NS / self.config.lockstep_idle_speed
            if lockstep and self.config.lockstep_idle_speed > 0
            else 0.0
        )
        last_tick_s = time.monotonic()
        while True:
            await clock.sleep_until_ns(deadline)
            if idle_gap_s and self.motion is None:
                await self._stand_by(last_tick_s + idle_gap_s)
            last_tick_s = time.monotonic()
            late_ns = 0 if lockstep else time.time_ns() - deadline
            self._tick()
            self._wake.clear()
            self._record_lateness(late_ns / 1e6, period)
            self._ticked.set()
            self._ticked.clear()
            deadline += period
            if clock.now_ns() >= deadline + period:
                # Fell more than a period behind: skip the missed ticks, keep the phase.
                skipped = (clock.now_ns() - deadline) // period
                self.missed += int(skipped)
                deadline += skipped * period

    async def _stand_by(self, until_s: float) -> None:
        """Lockstep, no motion: wait until ``until_s`` (monotonic) or a goal's arrival."""
        remaining = until_s - time.monotonic()
        if remaining > 0:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), remaining)

    def _record_lateness(self, late_ms: float, period_ns: int) -> None:
        """Tick lateness since start (a bounded window of recent ticks for the percentiles)."""
        self.ticks += 1
        self._lateness.append(late_ms)
        if late_ms * 1e6 > period_ns:
            self.missed += 1
        if self.ticks % 5 == 0:
            values = np.fromiter(self._lateness, float)
            self.ctx.gauge("tick_lateness_ms.p50", float(np.percentile(values, 50)))
            self.ctx.gauge("tick_lateness_ms.p99", float(np.percentile(values, 99)))
            self.ctx.gauge("tick_lateness_ms.max", float(values.max()))
            self.ctx.gauge("ticks", self.ticks)
            self.ctx.gauge("missed_ticks", self.missed)

    def _tick(self) -> None:
        state = self.states.latest()
        now_ns = self.ctx.clock.now_ns()
        motion = self.motion
        command: msgs.RobotCommand | None = None
        if motion is not None and state is not None:
            command = self._step_motion(motion, state, now_ns)
            self._state_was_stale = False  # the motion's own target is the one to hold
        if command is None:
            command = self._hold_command(state)
        if command is not None:
            self.seq += 1
            command.stamp_ns, command.seq = now_ns, self.seq
            self.ctx.publish("robot/command", command)

    def _step_motion(
        self, motion: _Motion, state: msgs.RobotState, now_ns: int
    ) -> msgs.RobotCommand | None:
        now_s = now_ns / NS
        if motion.kind == "neutral":
            error = np.abs(np.array(state.joint_positions) - np.array(motion.joints)).max()
            settled = max(map(abs, state.joint_velocities)) < 0.05
            # A stale state ends nothing here: the joint target does not depend on it, so the
            # move goes on until a fresh state shows it done or the deadline passes. (Ending it
            # would leave the hold on the previous target and send the arm back there.)
            fresh = self._age_s(state) <= self.config.state_timeout_s
            at_rest = fresh and error < self.config.neutral_tolerance and settled
            motion.settled_ticks = motion.settled_ticks + 1 if at_rest else 0
            if motion.settled_ticks >= 2:
                self.hold = self._joint_command(motion)
                self._end(msgs.MotionResult(status="succeeded"))
                return self._joint_command(motion)
            if now_s > motion.deadline_s:
                self._end(
                    msgs.MotionResult(
                        status="stalled",
                        reason=(
                            f"neutral pose not reached in {self.config.neutral_timeout_s:.0f} s "
                            f"(joint error {error:.3f} rad"
                            + (")" if fresh else "; the robot state is stale)")
                        ),
                    )
                )
                return None
            motion.goal.progress(msgs.MotionProgress(progress=0.0, phase="neutral"))
            return self._joint_command(motion)
        executor = motion.executor
        step = executor.step(
            now_s,
            np.array(state.ee_position),
            yaw_from_quaternion(np.array(state.ee_quaternion)),
            state.gripper_width,
            state.stamp_ns / NS,
        )
        command = self._pose_command(step.command)
        self.hold = command
        if step.done:
            self._end(msgs.MotionResult(status=str(step.status), reason=step.reason))
        else:
            motion.goal.progress(msgs.MotionProgress(progress=step.progress, phase=step.phase))
        return command

    def _joint_command(self, motion: _Motion) -> msgs.RobotCommand:
        return msgs.RobotCommand(
            stamp_ns=0, seq=0, mode="joints", joints=motion.joints, gripper=motion.gripper
        )

    def _pose_command(self, pose) -> msgs.RobotCommand:
        return msgs.RobotCommand(
            stamp_ns=0,
            seq=0,
            mode="pose",
            position=[float(v) for v in pose.position],
            quaternion=[float(v) for v in top_down_quaternion(pose.yaw)],
            gripper=float(pose.gripper),
        )

    def _hold_command(self, state: msgs.RobotState | None) -> msgs.RobotCommand | None:
        """Repeat the last target; before any, hold the measured pose. After the robot state
        was stale (a cut link, a robot that stopped on its own watchdog), hold where the arm
        is now: the old target may be centimetres away, and nothing asked to go there."""
        fresh = state is not None and self._age_s(state) <= self.config.state_timeout_s
        if not fresh:
            self._state_was_stale = True
        elif self._state_was_stale and self.hold is not None:
            self._state_was_stale = False
            self.hold = pose_hold(state, self.hold.gripper)
            self.ctx.event("motion", "robot state fresh again: holding where the arm is")
        if self.hold is None:
            if state is None:
                return None
            self.hold = pose_hold(state)
        return msgspec.structs.replace(self.hold)

    def _hold_here(self, reason: str) -> None:
        """Stop where the arm is now, keeping the gripper as commanded."""
        state = self.states.latest()
        if state is not None:
            gripper = self.hold.gripper if self.hold is not None else state.gripper_width
            self.hold = pose_hold(state, gripper)
        self.ctx.event("motion", f"motion stopped: {reason}; holding")

    def _end(self, result: msgs.MotionResult) -> None:
        motion, self.motion = self.motion, None
        if motion is not None and not motion.done.done():
            motion.done.set_result(result)

    async def shutdown(self) -> None:
        # Leave the arm holding where it is: one last hold command, then silence (the robot's
        # watchdog keeps it still).
        if getattr(self, "states", None) is not None:
            self._hold_here("controller shutting down")
            self._tick()
