"""The ``policy`` actor: a distilled student policy in place of reasoning, grasping and motion
planning, acting in its own 5 Hz loop on the runtime clock.

After ``policy/start`` and until it finishes or ``policy/stop``, every control tick it captures
the policy's cameras (the sim's ``capture``, not published), takes the ``robot/state`` of the
tick, runs the network in a worker thread and publishes a ``robot/command`` in ``twist`` mode
(linear, angular, gripper) stamped with the tick. The student predicts a chunk of actions per
tick; the chunks of consecutive ticks are blended (temporal ensembling, reset at every start and
every new subtask).

A start is taken up at a tick, never between two. With ``check_period_s`` the actor runs the
episode's subtasks itself (:mod:`moka_rt.policy.sequence`): it asks the sim's check at ticks,
goes on to the next subtask at the tick the check holds and fails one at its time limit or when
the arm stands still. With ``reset`` it first resets the sim at the tick, so the episode starts
from the seed's state on a tick boundary. In lockstep the sim waits for the tick's command, so
the frames, the state, the checks and the decisions all belong to the tick, and the same seed
gives the same trajectory.

While stopped it holds the arm with a pose command at where it stopped, so in lockstep the
world keeps stepping. It publishes ``robot/command`` every tick, as the controller does: run it
in configs without the controller.
"""

from __future__ import annotations

import asyncio
import contextlib
import time

import msgspec

from actors.camera_frames import capture_frames
from moka_rt import msgs
from moka_rt.motion.wire import pose_hold
from moka_rt.policy.commands import action_command, still_twist
from moka_rt.policy.messages import PolicyStart, PolicyStatus
from moka_rt.policy.run import PolicyRun
from moka_rt.policy.sequence import SubtaskEnd, SubtaskSequence, checked_sequence
from moka_rt.policy.stopping import StoppingRules
from moka_rt.runtime import Actor, CallError, LockstepClock


class PolicyActorConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    checkpoint: str
    """Student checkpoint written by ``moka-rt train``."""
    period_ms: int = 200
    threads: int = 1
    """torch CPU threads for inference (more spin-wait on a loaded machine)."""
    ensemble_decay: float = 0.1
    """Temporal ensembling: weight exp(-decay * age) per earlier prediction of a tick."""
    capture_timeout_s: float = 10.0
    call_timeout_s: float = 30.0
    """Timeout of the sim's ``reset`` and ``check`` calls."""
    max_linear_speed: float = 0.5
    """Commanded twists are clipped to these (m/s, rad/s)."""
    max_angular_speed: float = 1.5
    max_gripper: float = 0.08
    """Widest gripper opening (m) a command may ask for; the opening held after a reset."""
    hold_when_stopped: bool = True
    """Publish a hold command every tick while stopped (needed in lockstep)."""
    demonstration_factor: float = 1.5
    """A checked subtask fails after this many times its longest demonstration (kept in the
    checkpoint by ``moka-rt train``) when that is shorter than the start's time limit; 0: the
    time limit alone."""
    still_s: float = 0.0
    """A checked subtask fails once the arm has stood still this long (0: never): fingertip
    within ``still_distance_m`` and ``still_angle_rad``, gripper within ``still_gripper_m``."""
    still_distance_m: float = 0.005
    still_angle_rad: float = 0.05
    still_gripper_m: float = 0.002


class PolicyActor(Actor[PolicyActorConfig]):
    Config = PolicyActorConfig

    async def setup(self) -> None:
        from moka_rt.policy.inference import PolicyRunner

        self.runner = await self.ctx.run_blocking(
            PolicyRunner.load,
            self.config.checkpoint,
            self.config.threads,
            self.config.ensemble_decay,
        )
        self.period_s = self.config.period_ms / 1000
        cfg = self.config
        self.rules = StoppingRules(
            demonstration_factor=cfg.demonstration_factor,
            still_s=cfg.still_s,
            still_distance_m=cfg.still_distance_m,
            still_angle_rad=cfg.still_angle_rad,
            still_gripper_m=cfg.still_gripper_m,
        )
        self.states = self.ctx.subscribe("robot/state", msgs.RobotState)
        self.acting: PolicyRun | None = None
        self.last: PolicyRun | None = None
        """The newest run, kept after it ended for ``status``."""
        self.starting: PolicyStart | None = None
        """A start taken up at the next tick."""
        self.seq = 0
        self.hold: msgs.RobotCommand | None = None
        self.ctx.serve("start", self.start, PolicyStart)
        self.ctx.serve("stop", self.stop, msgs.Empty)
        self.ctx.serve("status", self.status, msgs.Empty)
        self.ctx.event(
            "policy",
            f"student {self.config.checkpoint} loaded: cameras {', '.join(self.runner.cameras)}",
        )

    # -- requests ------------------------------------------------------------------------------

    async def start(self, req: PolicyStart) -> PolicyStatus:
        if req.subtasks < 1:
            raise ValueError(f"start needs subtasks >= 1, got {req.subtasks}")
        self.starting = req
        return self._status()

    async def stop(self, _req: msgs.Empty) -> PolicyStatus:
        self.starting = None
        if self.acting is not None:
            run, self.acting = self.acting, None
            self.hold = self._hold_here()
            self.ctx.event("policy", f"stopped after {run.ticks} ticks; holding")
        return self._status()

    async def status(self, _req: msgs.Empty) -> PolicyStatus:
        return self._status()

    def _status(self) -> PolicyStatus:
        if self.starting is not None:
            return PolicyStatus(
                running=True, instruction=self.starting.instruction, subtask=self.starting.subtask
            )
        run = self.acting or self.last
        if run is None:
            return PolicyStatus(running=False)
        return run.status(self.acting is not None, self.period_s)

    # -- the loop ------------------------------------------------------------------------------

    async def run(self) -> None:
        clock = self.ctx.clock
        if isinstance(clock, LockstepClock):
            await clock.wait_started()
        period = self.config.period_ms * 1_000_000
        deadline = clock.now_ns()
        while True:
            await clock.sleep_until_ns(deadline)
            command = await self._tick(deadline)
            if command is None and self.config.hold_when_stopped:
                # Running but no action this tick: hold where the arm is, not where it stopped.
                running = self.acting is not None
                command = self._hold_here() if running else (self.hold or self._hold_here())
                # No robot state yet: this process subscribed after the sim's last one, and in
                # lockstep the world steps (and publishes one) only once this tick is commanded.
                command = command or still_twist(self.config.max_gripper)
            if command is not None:
                self.seq += 1
                stamped = msgspec.structs.replace(command, stamp_ns=deadline, seq=self.seq)
                self.ctx.publish("robot/command", stamped)
            deadline += period
            if clock.now_ns() >= deadline + period:
                skipped = (clock.now_ns() - deadline) // period
                self.ctx.count("missed_ticks", skipped)
                deadline += skipped * period

    async def _tick(self, tick_ns: int) -> msgs.RobotCommand | None:
        """This tick's command (None: hold)."""
        if self.starting is not None:
            self._begin(self.starting)
            self.starting = None
        run = self.acting
        if run is None:
            return None
        if run.reset_pending:
            return await self._reset(run)
        state = await self._state_at(tick_ns)
        if state is None:
            return None
        sequence = run.sequence
        if sequence is not None:
            ended = await self._decide(sequence, state)
            if sequence.finished:
                self._finish(run, state)
                return None
            if ended is not None:
                # A new subtask: the chunks predicted for the previous one no longer apply.
                self.runner.reset()
        command = await self._act(run, state)
        if sequence is not None:
            # A tick without frames (the arm held) still counts towards the time limit.
            sequence.acted()
        return command

    def _begin(self, req: PolicyStart) -> None:
        sequence = None
        if req.check_period_s > 0:
            sequence = checked_sequence(
                req.subtask,
                req.subtasks,
                period_s=self.period_s,
                check_period_s=req.check_period_s,
                time_limit_s=req.time_limit_s,
                demonstrated_s=lambda index: self.runner.demonstrated_s(req.instruction, index),
                rules=self.rules,
            )
        self.runner.reset()
        self.acting = self.last = PolicyRun(req, sequence, reset_pending=req.reset)
        self.hold = None
        limits_text = (
            ", limits " + ", ".join(f"{limit.seconds:g} s" for limit in sequence.limits)
            if sequence is not None
            else ""
        )
        self.ctx.event(
            "policy",
            f"acting on {req.instruction!r}, subtask {req.subtask + 1}"
            + (f" of {req.subtasks} in order" if req.subtasks > 1 else "")
            + limits_text,
        )

    async def _reset(self, run: PolicyRun) -> msgs.RobotCommand | None:
        """Reset the sim at this tick; the tick's command holds still, with the gripper open.
        The student acts from the next tick, on the state the reset period stepped to."""
        run.reset_pending = False
        req = msgs.ResetRequest(task=run.start.task, seed=run.start.seed)
        try:
            await self.ctx.call(
                "sim", "reset", req, msgs.TaskInfo, timeout=self.config.call_timeout_s
            )
        except CallError as exc:
            self._fail(run, f"the sim's reset failed: {exc}")
            return None
        return still_twist(self.config.max_gripper)

    async def _decide(self, sequence: SubtaskSequence, state: msgs.RobotState) -> SubtaskEnd | None:
        """Check the current subtask if due; the subtask's end if it ended at this tick."""
        index = sequence.current
        assert index is not None
        end = None
        if sequence.observe(state.ee_position, state.ee_quaternion, state.gripper_width):
            try:
                reply = await self.ctx.call(
                    "sim",
                    "check",
                    msgs.SubtaskIndex(index=index),
                    msgs.CheckReply,
                    timeout=self.config.call_timeout_s,
                )
                end = sequence.decide(reply.success)
            except CallError as exc:
                end = sequence.fail(f"the sim's check failed: {exc}")
        else:
            end = sequence.decide(None)
        if end is not None:
            outcome = "success" if end.success else f"failure ({end.reason})"
            self.ctx.event(
                "policy",
                f"subtask {end.index + 1}: {outcome} after {end.ticks} ticks",
                level="info" if end.success else "warning",
            )
        return end

    def _finish(self, run: PolicyRun, state: msgs.RobotState) -> None:
        self.acting = None
        self.hold = pose_hold(state)
        self.ctx.event("policy", f"finished after {run.ticks} ticks; holding")

    def _fail(self, run: PolicyRun, reason: str) -> None:
        if run.sequence is not None:
            run.sequence.fail(reason)
        self.acting = None
        self.ctx.event("policy", f"stopped: {reason}", level="warning")

    async def _state_at(self, tick_ns: int) -> msgs.RobotState | None:
        """The newest ``robot/state``; in lockstep, the one of this tick (the sim publishes it
        as the previous period ends, possibly just after the tick itself arrived)."""
        state = self.states.latest()
        if not isinstance(self.ctx.clock, LockstepClock):
            return state
        deadline = time.monotonic() + self.config.capture_timeout_s
        while state is None or state.stamp_ns < tick_ns:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.ctx.count("stale_states")
                return state
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.states.wait(), remaining)
            state = self.states.latest()
        return state

    async def _act(self, run: PolicyRun, state: msgs.RobotState) -> msgs.RobotCommand | None:
        from moka_rt.dataset.features import state_vector

        try:
            frames = await capture_frames(
                self.ctx, self.runner.cameras, self.config.capture_timeout_s
            )
        except CallError as exc:
            # On a loaded machine the sim can miss its liveliness for a moment: skip the tick
            # (the arm holds) rather than take the actor down with it.
            run.capture_failures += 1
            self.ctx.count("capture_failures")
            self.ctx.log.warning("tick without cameras (holding): %s", exc)
            return None
        images = {f.camera: f.rgb.to_numpy() for f in frames}
        proprioception = state_vector(
            state.ee_position, state.ee_quaternion, state.gripper_width, state.joint_positions
        )
        started = time.perf_counter()
        action = await self.ctx.run_blocking(
            self.runner.act, images, proprioception, run.start.instruction, run.subtask
        )
        run.inference_ms.append((time.perf_counter() - started) * 1e3)
        run.ticks += 1
        cfg = self.config
        return action_command(action, cfg.max_linear_speed, cfg.max_angular_speed, cfg.max_gripper)

    def _hold_here(self) -> msgs.RobotCommand | None:
        state = self.states.latest()
        return None if state is None else pose_hold(state)
