"""The ``policy`` actor: a distilled student policy in place of reasoning, grasping and motion
planning, acting in its own 5 Hz loop on the runtime clock.

After ``policy/start`` (the instruction and the subtask index) and until ``policy/stop``, every
control period it captures the policy's cameras (the sim's ``capture``, not published), reads
the newest ``robot/state``, runs the network in a worker thread and publishes a
``robot/command`` in ``twist`` mode (linear, angular, gripper) stamped with the tick. The
student predicts a chunk of actions per tick; the chunks of consecutive ticks are blended
(temporal ensembling, reset at every start). While stopped it holds the arm with a pose command
at where it stopped, so in lockstep the world keeps stepping. It publishes ``robot/command``
every tick, as the controller does: run it in configs without the controller.
"""

from __future__ import annotations

import time

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.policy.messages import PolicyStart, PolicyStatus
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
    max_linear_speed: float = 0.5
    """Commanded twists are clipped to these (m/s, rad/s)."""
    max_angular_speed: float = 1.5
    max_gripper: float = 0.08
    """Widest gripper opening (m) a command may ask for."""
    hold_when_stopped: bool = True
    """Publish a hold command every tick while stopped (needed in lockstep)."""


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
        self.states = self.ctx.subscribe("robot/state", msgs.RobotState)
        self.instruction: str | None = None
        self.subtask = 0
        self.ticks = 0
        self.seq = 0
        self._inference_ms: list[float] = []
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
        self.instruction = req.instruction
        self.subtask = req.subtask
        self.ticks = 0
        self._inference_ms.clear()
        self.runner.reset()
        self.ctx.event("policy", f"acting on {req.instruction!r}, subtask {req.subtask + 1}")
        return self._status()

    async def stop(self, _req: msgs.Empty) -> PolicyStatus:
        if self.instruction is not None:
            self.instruction = None
            self.hold = self._hold_here()
            self.ctx.event("policy", f"stopped after {self.ticks} ticks; holding")
        return self._status()

    async def status(self, _req: msgs.Empty) -> PolicyStatus:
        return self._status()

    def _status(self) -> PolicyStatus:
        mean = float(np.mean(self._inference_ms)) if self._inference_ms else 0.0
        return PolicyStatus(
            running=self.instruction is not None,
            instruction=self.instruction or "",
            ticks=self.ticks,
            mean_inference_ms=mean,
            subtask=self.subtask,
        )

    # -- the loop ------------------------------------------------------------------------------

    async def run(self) -> None:
        clock = self.ctx.clock
        if isinstance(clock, LockstepClock):
            await clock.wait_started()
        period = self.config.period_ms * 1_000_000
        deadline = clock.now_ns()
        while True:
            await clock.sleep_until_ns(deadline)
            command = await self._act() if self.instruction is not None else None
            if command is None and self.config.hold_when_stopped:
                # Running but no action this tick: hold where the arm is, not where it stopped.
                running = self.instruction is not None
                command = self._hold_here() if running else (self.hold or self._hold_here())
            if command is not None:
                self.seq += 1
                stamped = msgspec.structs.replace(command, stamp_ns=deadline, seq=self.seq)
                self.ctx.publish("robot/command", stamped)
            deadline += period
            if clock.now_ns() >= deadline + period:
                skipped = (clock.now_ns() - deadline) // period
                self.ctx.count("missed_ticks", skipped)
                deadline += skipped * period

    async def _act(self) -> msgs.RobotCommand | None:
        from moka_rt.dataset.features import state_vector

        instruction, subtask = self.instruction, self.subtask
        try:
            frames = [
                await self.ctx.call(
                    "sim",
                    "capture",
                    msgs.CaptureRequest(camera=camera, publish=False),
                    msgs.CameraFrame,
                    timeout=self.config.capture_timeout_s,
                )
                for camera in self.runner.cameras
            ]
        except CallError as exc:
            # On a loaded machine the sim can miss its liveliness for a moment: skip the tick
            # (the arm holds) rather than take the actor down with it.
            self.ctx.count("capture_failures")
            self.ctx.log.warning("tick without cameras (holding): %s", exc)
            return None
        state = self.states.latest()
        if state is None or instruction is None:
            return None
        images = {f.camera: f.rgb.to_numpy() for f in frames}
        proprioception = state_vector(
            state.ee_position, state.ee_quaternion, state.gripper_width, state.joint_positions
        )
        started = time.perf_counter()
        action = await self.ctx.run_blocking(
            self.runner.act, images, proprioception, instruction, subtask
        )
        self._inference_ms.append((time.perf_counter() - started) * 1e3)
        self.ticks += 1
        return msgs.RobotCommand(
            stamp_ns=0,
            seq=0,
            mode="twist",
            linear=_clip(action[:3], self.config.max_linear_speed),
            angular=_clip(action[3:6], self.config.max_angular_speed),
            gripper=float(np.clip(action[6], 0.0, self.config.max_gripper)),
        )

    def _hold_here(self) -> msgs.RobotCommand | None:
        state = self.states.latest()
        if state is None:
            return None
        return msgs.RobotCommand(
            stamp_ns=0,
            seq=0,
            mode="pose",
            position=list(state.ee_position),
            quaternion=list(state.ee_quaternion),
            gripper=state.gripper_width,
        )


def _clip(vector: np.ndarray, limit: float) -> list[float]:
    norm = float(np.linalg.norm(vector))
    scale = limit / norm if norm > limit else 1.0
    return [float(v) * scale for v in vector]
