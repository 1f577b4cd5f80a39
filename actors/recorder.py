"""The ``recorder`` actor: records demonstrations into a LeRobot dataset.

Between ``recorder/begin`` and ``recorder/end`` it samples once per control period on the
runtime clock: the ``top``, ``front`` and ``wrist`` frames (the sim's ``capture``, not
published), the newest ``robot/state`` and the command for that tick (``robot/command``), and
appends the frame with its action label (:mod:`moka_rt.dataset.labels`) to the episode.
``recorder/subtask`` marks subtask boundaries; ``recorder/end`` commits the episode if it
succeeded (or ``keep_failed``), atomically. Each sampled tick is acknowledged on
``recorder/sampled`` so a lockstep time source can wait for the frames before stepping on.
Encoding and file work run off the event loop.
"""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

import msgspec

from actors.camera_frames import capture_frames
from moka_rt import msgs
from moka_rt.dataset.messages import BeginEpisode, EndEpisode, RecorderStatus, SubtaskStart
from moka_rt.runtime import Actor, CallError, LockstepClock

NS = 1_000_000_000


class RecorderConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    root: str = "datasets/moka"
    """Dataset folder (created if missing; an existing one is appended to)."""
    cameras: list[str] = msgspec.field(default_factory=lambda: ["top", "front", "wrist"])
    width: int = 320
    height: int = 240
    """Stored frame size (frames are resized to it)."""
    period_ms: Annotated[int, msgspec.Meta(gt=0)] = 200
    """Sampling period: the 5 Hz control period, also the dataset's fps."""
    keep_failed: bool = False
    codec: str = "libx264"
    crf: int = 23
    command_wait_s: float = 0.5
    """Wall time to wait for the tick's command before using the newest one."""
    capture_timeout_s: float = 10.0
    max_linear_speed: float = 1.0
    max_angular_speed: float = 2.5


class RecorderActor(Actor[RecorderConfig]):
    Config = RecorderConfig

    async def setup(self) -> None:
        from moka_rt.dataset import DatasetSpec, DatasetWriter, VideoSettings
        from moka_rt.dataset.labels import ActionLabeler

        cfg = self.config
        if 1000 % cfg.period_ms:
            raise ValueError(f"recorder.period_ms {cfg.period_ms} must divide 1000 (integer fps)")
        spec = DatasetSpec(
            fps=1000 // cfg.period_ms,
            cameras=tuple(cfg.cameras),
            width=cfg.width,
            height=cfg.height,
            video=VideoSettings(codec=cfg.codec, crf=cfg.crf),
        )
        self.writer = await self.ctx.run_blocking(
            DatasetWriter, cfg.root, spec, keep_failed=cfg.keep_failed
        )
        self._labeler_type = ActionLabeler
        self.states = self.ctx.subscribe("robot/state", msgs.RobotState)
        self.commands = self.ctx.subscribe("robot/command", msgs.RobotCommand)
        self.episode = None
        self.labeler = None
        self.subtask_index = 0
        self._lock = asyncio.Lock()
        self._acks = 0
        self.ctx.serve("begin", self.begin, BeginEpisode)
        self.ctx.serve("subtask", self.subtask, SubtaskStart)
        self.ctx.serve("end", self.end, EndEpisode)
        self.ctx.serve("status", self.status, msgs.Empty)
        self.ctx.event(
            "dataset",
            f"recording into {cfg.root}: {self.writer.total_episodes} episodes so far",
            episodes=self.writer.total_episodes,
        )

    # -- requests ------------------------------------------------------------------------------

    async def begin(self, req: BeginEpisode) -> RecorderStatus:
        async with self._lock:
            if self.episode is not None:
                self.episode.discard("a new episode began before this one ended")
            self.episode = self.writer.begin_episode(
                req.instruction, task_name=req.task, seed=req.seed
            )
            self.subtask_index = 0
            self.labeler = self._labeler_type(
                self.config.period_ms / 1000,
                self.config.max_linear_speed,
                self.config.max_angular_speed,
            )
        self.ctx.event("episode", f"recording {req.task} seed {req.seed}: {req.instruction!r}")
        return self._status()

    async def subtask(self, req: SubtaskStart) -> RecorderStatus:
        """Ticks sampled from now on belong to subtask ``req.index`` (no lock: a sample in
        flight keeps the subtask it started with)."""
        if self.episode is None:
            raise RuntimeError("no episode is being recorded: call recorder/begin first")
        self.episode.begin_subtask(req.index, req.instruction)
        self.subtask_index = req.index
        return self._status()

    async def end(self, req: EndEpisode) -> RecorderStatus:
        async with self._lock:
            episode = self.episode
            if episode is None:
                return RecorderStatus(recording=False, episodes=self.writer.total_episodes)
            await self._write(self.labeler.flush())
            self.episode = None
            summary = await self.ctx.run_blocking(episode.finish, req.success)
        status = RecorderStatus(
            recording=False,
            frames=summary.frames,
            episodes=self.writer.total_episodes,
            kept=summary.kept,
            episode_index=summary.index,
            reason=summary.reason,
        )
        self.ctx.event(
            "episode",
            f"episode {'kept as #' + str(summary.index) if summary.kept else 'dropped'}: "
            f"{summary.frames} frames{'; ' + summary.reason if summary.reason else ''}",
            kept=summary.kept,
            frames=summary.frames,
        )
        return status

    async def status(self, _req: msgs.Empty) -> RecorderStatus:
        return self._status()

    def _status(self) -> RecorderStatus:
        return RecorderStatus(
            recording=self.episode is not None,
            frames=self.episode.frames if self.episode is not None else 0,
            episodes=self.writer.total_episodes,
        )

    # -- sampling ------------------------------------------------------------------------------

    async def run(self) -> None:
        clock = self.ctx.clock
        if isinstance(clock, LockstepClock):
            await clock.wait_started()
        period = self.config.period_ms * 1_000_000
        deadline = clock.now_ns()
        while True:
            await clock.sleep_until_ns(deadline)
            if self.episode is not None:
                async with self._lock:
                    if self.episode is not None:
                        await self._sample(deadline)
            deadline += period
            if clock.now_ns() >= deadline + period:
                self.ctx.count("missed_ticks", (clock.now_ns() - deadline) // period)
                deadline += (clock.now_ns() - deadline) // period * period

    async def _sample(self, tick_ns: int) -> None:
        subtask = self.subtask_index
        try:
            frames = await capture_frames(
                self.ctx, self.config.cameras, self.config.capture_timeout_s
            )
        except CallError as exc:
            # A capture that failed (the sim briefly unreachable) costs this tick, not the
            # recording: the tick is acknowledged so the lockstep barrier goes on.
            self.ctx.count("capture_failures")
            self.log.warning("tick skipped, no frames: %s", exc)
            frames = None
        state = self.states.latest()
        self._acks += 1
        self.ctx.publish("recorder/sampled", msgs.ClockTick(stamp_ns=tick_ns, seq=self._acks))
        if frames is None:
            return
        if state is None:
            self.ctx.count("ticks_without_state")
            return
        command = await self._command_for(tick_ns)
        images = {f.camera: f.rgb.to_numpy() for f in frames}
        await self._write(self.labeler.push(images, state, command, subtask))

    async def _command_for(self, tick_ns: int) -> msgs.RobotCommand | None:
        """The command stamped at or after the tick, or after a short wait the newest one."""
        deadline = time.monotonic() + self.config.command_wait_s
        command = self.commands.latest()
        while command is None or command.stamp_ns < tick_ns:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.ctx.count("late_commands")
                return command
            try:
                command = await self.commands.next(timeout=remaining)
            except TimeoutError:
                return self.commands.latest()
        return command

    async def _write(self, frame) -> None:
        if frame is None or self.episode is None:
            return
        await self.ctx.run_blocking(
            self.episode.add_frame, frame.images, frame.state, frame.action, frame.payload
        )

    async def shutdown(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            await self.ctx.run_blocking(writer.close)
