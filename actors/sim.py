"""The ``sim`` actor: the MuJoCo world (robot, cameras, task) behind the robot and camera keys.

Publishes ``robot/state`` at ``state_hz``, tracks ``robot/command`` (latest wins; a command older
than the watchdog timeout holds the arm still), and serves ``capture``, ``segment``, ``truth``,
``reset``, ``task``, ``check`` and ``ground_truth``. In ``lockstep`` it is the runtime's time
source. Every world call runs on a worker thread, never on the event loop, one at a time:
renders and queries on the world thread (MuJoCo's GL context belongs to the thread that made
it), and in lockstep the physics steps on a thread of its own at a lower CPU priority.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import os
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, TypeVar

import msgspec

from moka_rt import msgs
from moka_rt.runtime import Actor, LockstepClock, LockstepDriver

if TYPE_CHECKING:
    import numpy as np

    from moka_rt.sim.cameras import CameraImage

T = TypeVar("T")
NS = 1_000_000_000
KEPT_SEGMENTATIONS = 4
"""Frames captured with their segmentation that ``sim/segment`` can still answer for."""
Positive = Annotated[float, msgspec.Meta(gt=0)]
PositiveInt = Annotated[int, msgspec.Meta(gt=0)]


class SimConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    task: str = "drawer_closing"
    seed: int = 0
    state_hz: Positive = 50.0
    """Rate of ``robot/state`` (and of physics chunks between commands)."""
    ik_hz: Positive = 100.0
    """Rate of the differential IK (100-500 Hz; 100 keeps the sim above 20x real time)."""
    watchdog_s: float = 0.5
    """A command older than this makes the arm hold still."""
    control_period_ms: PositiveInt = 200
    """Lockstep: runtime time advances in steps of this (the controller's period)."""
    barrier_timeout_s: float = 2.0
    """Lockstep: advance anyway when no command for the period came within this (wall) time."""
    lockstep_wait_for: list[str] = []
    """Lockstep: keys (relative to the namespace) of :class:`ClockTick` acknowledgements, e.g.
    ``recorder/sampled``, that the period also waits for: until the key's newest stamp is at
    least the tick's. A key that did not acknowledge the previous tick is idle (a recorder
    between episodes) and is not waited for, so it never costs the barrier timeout per tick."""
    width: PositiveInt = 640
    height: PositiveInt = 480
    robot: str = "builtin"
    """``builtin`` (the primitive Panda) or ``menagerie`` (MuJoCo Menagerie's meshed Panda)."""
    menagerie_path: str = ""
    """Menagerie checkout for ``robot = "menagerie"``; empty: ``$MOKA_RT_MENAGERIE``."""
    lockstep_physics_nice: Annotated[int, msgspec.Meta(ge=0, le=19)] = 10
    """Lockstep: the physics steps on a thread this much nicer than the process (0: the world
    thread, at its priority). In lockstep the physics is the batch part of a run, as fast as
    the CPU allows: the runtime's perception and planning, this worker's and the others', get
    a core first. The steps and their results are the same."""


_COMMAND_FIELDS = {
    "pose": (("position", 3), ("quaternion", 4)),
    "twist": (("linear", 3), ("angular", 3)),
    "joints": (("joints", None),),
}
"""Mode -> the fields it uses and their lengths (None: one value per joint of the arm)."""


def command_fault(cmd: msgs.RobotCommand, joints: int) -> str:
    """What makes ``cmd`` unusable for an arm of ``joints`` joints, "" when nothing: an unknown
    mode, a field of the wrong length, a number that is not finite, a zero quaternion. Such a
    command never reaches the world (NaN targets would make the physics unstable)."""
    fields = _COMMAND_FIELDS.get(cmd.mode)
    if fields is None:
        return f"unknown command mode {cmd.mode!r}; expected pose, twist or joints"
    for name, size in fields:
        values = getattr(cmd, name)
        size = joints if size is None else size
        if len(values) != size:
            return f"a {cmd.mode} command needs {size} values in {name}, got {len(values)}"
        if not all(math.isfinite(v) for v in values):
            return f"{name} {values} has a value that is not finite"
    if not math.isfinite(cmd.gripper):
        return f"gripper {cmd.gripper} is not finite"
    if cmd.mode == "pose" and math.fsum(v * v for v in cmd.quaternion) < 1e-12:
        return "the quaternion is zero"
    return ""


def _be_nicer(increment: int) -> None:
    """Raise the calling thread's niceness (Linux: per thread) by ``increment``."""
    try:
        tid = threading.get_native_id()
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + increment))
    except OSError as exc:
        logging.getLogger(__name__).warning("physics thread keeps its priority: %s", exc)


class SimActor(Actor[SimConfig]):
    Config = SimConfig

    async def setup(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sim-world")
        self._world_lock = threading.Lock()
        """Held by whichever thread uses the world (world and physics threads)."""
        self._physics_pool = self._pool
        nice = self.config.lockstep_physics_nice
        if isinstance(self.ctx.clock, LockstepClock) and nice > 0:
            self._physics_pool = concurrent.futures.ThreadPoolExecutor(
                1, thread_name_prefix="sim-physics", initializer=_be_nicer, initargs=(nice,)
            )
        from moka_rt.sim.world import SimWorld

        cfg = self.config
        self.world = await self._in_world(
            lambda: SimWorld(
                cfg.task,
                cfg.seed,
                ik_hz=cfg.ik_hz,
                watchdog_s=cfg.watchdog_s,
                render_size=(cfg.width, cfg.height),
                robot=cfg.robot,
                menagerie_path=cfg.menagerie_path or None,
            )
        )
        from moka_rt.sim import wire

        self.wire = wire
        self._joints = await self._in_world(lambda: len(self.world.robot_state().q))
        self.commands = self.ctx.subscribe("robot/command", msgs.RobotCommand)
        self.acks = [self.ctx.subscribe(key, msgs.ClockTick) for key in cfg.lockstep_wait_for]
        self._applied_seq = -1
        self._seq = 0
        self._frame_seq = 0
        self._segmented: dict[int, tuple[str, object]] = {}
        """seq -> (camera, geom ids) of the last frames captured with their segmentation."""
        self._period_ns = cfg.control_period_ms * 1_000_000
        self.ctx.serve("capture", self.capture, msgs.CaptureRequest)
        self.ctx.serve("segment", self.segment, msgs.SegmentRequest)
        self.ctx.serve("truth", self.truth, msgs.Empty)
        self.ctx.serve("reset", self.reset, msgs.ResetRequest)
        self.ctx.serve("task", self.task_info, msgs.Empty)
        self.ctx.serve("check", self.check, msgs.SubtaskIndex)
        self.ctx.serve("ground_truth", self.ground_truth, msgs.SubtaskIndex)

    async def _in_world(
        self, fn: Callable[[], T], pool: concurrent.futures.Executor | None = None
    ) -> T:
        def locked() -> T:
            with self._world_lock:
                return fn()

        executor = pool or self._pool
        return await asyncio.get_running_loop().run_in_executor(executor, locked)

    # -- stepping ------------------------------------------------------------------------------

    def _apply_command(self, now_ns: int) -> None:
        """Give the newest command to the world (on the world thread), with its age."""
        cmd = self.commands.latest()
        if cmd is None or (cmd.seq == self._applied_seq and cmd.stamp_ns == self._applied_stamp):
            return
        self._applied_seq, self._applied_stamp = cmd.seq, cmd.stamp_ns
        stamp_s = self.world.time - max(0, now_ns - cmd.stamp_ns) / NS
        try:
            fault = command_fault(cmd, self._joints)
            if fault:
                raise ValueError(fault)
            if cmd.mode == "pose":
                self.world.set_pose_command(cmd.position, cmd.quaternion, cmd.gripper, stamp_s)
            elif cmd.mode == "twist":
                self.world.set_twist_command(cmd.linear, cmd.angular, cmd.gripper, stamp_s)
            else:
                self.world.set_joint_command(cmd.joints, cmd.gripper, stamp_s)
        except (ValueError, TypeError) as exc:
            self.ctx.count("bad_commands")
            self.log.warning("ignored robot/command seq %d: %s", cmd.seq, exc)

    async def _advance(self, start_ns: int, end_ns: int) -> None:
        """Step the world from ``start_ns`` to ``end_ns`` in state-rate chunks, each its own job
        on the world thread, so a capture or segmentation request waits one chunk at most."""
        chunk_ns = int(NS / self.config.state_hz)
        now = start_ns

        def chunk(first: bool) -> msgs.RobotState:
            nonlocal now
            if first:
                self._apply_command(now)
            dt = min(chunk_ns, end_ns - now)
            self.world.step(dt / NS)
            now += dt
            self._seq += 1
            return self.wire.robot_state(self.world.robot_state(), now, self._seq)

        first = True
        while now < end_ns:
            state = await self._in_world(lambda f=first: chunk(f), self._physics_pool)
            self.ctx.publish("robot/state", state)
            first = False

    async def run(self) -> None:
        self._applied_stamp = -1
        # One state before the first period, so a controller never starts without one.
        self._seq += 1
        state = await self._in_world(self.world.robot_state)
        self.ctx.publish(
            "robot/state", self.wire.robot_state(state, self.ctx.clock.now_ns(), self._seq)
        )
        if isinstance(self.ctx.clock, LockstepClock):
            await self._run_lockstep(self.ctx.clock)
        else:
            await self._run_realtime()

    async def _run_realtime(self) -> None:
        clock = self.ctx.clock
        chunk_ns = int(NS / self.config.state_hz)
        now = clock.now_ns()
        while True:
            await clock.sleep_until_ns(now + chunk_ns)
            target = clock.now_ns()
            # Catch up after a slow render, but never more than 5 chunks at once.
            start = max(now, target - 5 * chunk_ns)
            if start > now:
                self.ctx.count("physics_time_dropped_ms", (start - now) / 1e6)
            await self._advance(start, target)
            self.ctx.publish("clock", msgs.ClockTick(stamp_ns=target, seq=self._seq))
            now = target

    async def _run_lockstep(self, clock: LockstepClock) -> None:
        async def barrier(t: int) -> None:
            while True:
                cmd = self.commands.latest()
                if cmd is not None and cmd.stamp_ns >= t:
                    break
                await self.commands.wait()
            for acks in self.acks:
                ack = acks.latest()
                if ack is None or ack.stamp_ns < t - self._period_ns:
                    continue
                while ack.stamp_ns < t:
                    await acks.wait()
                    ack = acks.latest()

        def tick(t: int, seq: int) -> None:
            clock.advance(t)
            self.ctx.publish(
                "clock", msgs.ClockTick(stamp_ns=t, seq=seq, period_ns=self._period_ns)
            )

        driver = LockstepDriver(
            period_ns=self._period_ns,
            publish_tick=tick,
            advance=self._advance,
            barrier=barrier,
            barrier_timeout_s=self.config.barrier_timeout_s,
            start_ns=clock.now_ns(),
        )
        self.driver = driver
        await driver.run()

    # -- requests ------------------------------------------------------------------------------

    async def capture(self, req: msgs.CaptureRequest) -> msgs.CameraFrame:
        stamp = self.ctx.clock.now_ns()
        names = list(req.segment)
        segmented = req.segmentation or bool(names)
        masks: list[msgs.ObjectMask] = []
        if segmented:
            image, geoms, masks = await self._in_world(
                lambda: self._render_segmented(req.camera, names)
            )
        else:
            image = await self._in_world(lambda: self.world.render(req.camera))
        self._frame_seq += 1
        if segmented:
            self._segmented[self._frame_seq] = (req.camera, geoms)
            while len(self._segmented) > KEPT_SEGMENTATIONS:
                del self._segmented[min(self._segmented)]
        frame = self.wire.camera_frame(image, req.camera, stamp, self._frame_seq)
        if req.publish:
            self.ctx.publish(self.ctx.keys.camera(req.camera), frame, large=True)
        # The masks answer this request only: the camera stream carries the frame alone.
        return msgspec.structs.replace(frame, masks=masks) if masks else frame

    def _render_segmented(
        self, camera: str, names: list[str]
    ) -> tuple[CameraImage, np.ndarray, list[msgs.ObjectMask]]:
        """On the world thread: the frame, its geom ids, and the masks of ``names`` in it (none
        when one is not visible: ``sim/segment`` of the kept frame then raises its error)."""
        from moka_rt.sim.errors import UnknownObjectError

        image, geoms = self.world.render_with_segmentation(camera)
        if not names:
            return image, geoms, []
        try:
            found = self.world.objects.masks(geoms, names)
        except UnknownObjectError:
            return image, geoms, []
        return image, geoms, self.wire.object_masks(found).masks

    async def segment(self, req: msgs.SegmentRequest) -> msgs.SegmentReply:
        if req.frame_seq < 0:
            masks = await self._in_world(lambda: self.world.segment(req.camera, list(req.names)))
            return self.wire.object_masks(masks)
        kept = self._segmented.get(req.frame_seq)
        if kept is None or kept[0] != req.camera:
            raise ValueError(
                f"no segmentation kept of {req.camera!r} frame {req.frame_seq}; kept: "
                f"{sorted(self._segmented)} (capture with segmentation=true, or frame_seq=-1)"
            )
        objects = self.world.objects
        masks = await asyncio.to_thread(objects.masks, kept[1], list(req.names))
        return self.wire.object_masks(masks)

    async def truth(self, _req: msgs.Empty) -> msgs.Truth:
        def read() -> msgs.Truth:
            task = self.world.task.name if self.world.task else ""
            return self.wire.truth(
                self.world.truth(), task, self.world.seed, self.ctx.clock.now_ns()
            )

        return await self._in_world(read)

    async def reset(self, req: msgs.ResetRequest) -> msgs.TaskInfo:
        def do_reset() -> msgs.TaskInfo:
            self.world.reset(req.task or None, None if req.seed < 0 else req.seed)
            self._segmented.clear()
            return self._task_info()

        info = await self._in_world(do_reset)
        self.ctx.event(
            "reset", f"reset to {info.task} seed {info.seed}", task=info.task, seed=info.seed
        )
        return info

    def _task_info(self) -> msgs.TaskInfo:
        if self.world.task is None:
            raise ValueError("the world has no task")
        return self.wire.task_info(self.world.task, self.world.seed)

    async def task_info(self, _req: msgs.Empty) -> msgs.TaskInfo:
        return await self._in_world(self._task_info)

    async def check(self, req: msgs.SubtaskIndex) -> msgs.CheckReply:
        ok = await self._in_world(lambda: self.world.check(self._index(req.index)))
        return msgs.CheckReply(index=req.index, success=bool(ok))

    async def ground_truth(self, req: msgs.SubtaskIndex) -> msgs.GroundTruth:
        gt = await self._in_world(lambda: self.world.ground_truth(self._index(req.index)))
        return self.wire.ground_truth(req.index, gt)

    def _index(self, index: int) -> int:
        count = len(self.world.task.subtasks) if self.world.task else 0
        if not 0 <= index < count:
            raise IndexError(f"subtask index {index} out of range: the task has {count}")
        return index

    async def shutdown(self) -> None:
        world = getattr(self, "world", None)
        if world is not None:
            # Leave the arm holding still and free the GL context on its own thread.
            await self._in_world(world.close)
        self._pool.shutdown(wait=False)
        if self._physics_pool is not self._pool:
            self._physics_pool.shutdown(wait=False)
