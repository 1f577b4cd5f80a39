"""The ``sim`` actor over real Zenoh: frames, segmentation, truth, state rate, commands, the
watchdog, and deterministic lockstep."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.runtime import LockstepClock, RemoteError
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
clock = "{clock}"
lease_ms = 1000

[groups.world]
actors = ["sim"]

[sim]
task = "drawer_closing"
seed = {seed}
barrier_timeout_s = 5.0
"""

TOP_DOWN = [0.0, 1.0, 0.0, 0.0]  # fingers down, yaw 0 (w, x, y, z)


def make(tmp_path, clock: str = "realtime", seed: int = 0):
    port = free_port()
    ns = f"s{port}"
    cfg = write_config(
        tmp_path / f"sim-{port}.toml", CONFIG.format(ns=ns, port=port, clock=clock, seed=seed)
    )
    return port, ns, cfg


def pose_command(stamp_ns: int, seq: int, position) -> msgs.RobotCommand:
    return msgs.RobotCommand(
        stamp_ns=stamp_ns,
        seq=seq,
        mode="pose",
        position=list(position),
        quaternion=TOP_DOWN,
        gripper=0.08,
    )


async def test_sim_serves_frames_masks_truth_and_tracks_commands(tmp_path):
    port, ns, cfg = make(tmp_path)
    async with router(port):
        with spawn(group_process(cfg, "world")):
            async with client_context(port, ns) as ctx:
                states = ctx.subscribe("robot/state", msgs.RobotState, queue=1000)
                frames = ctx.subscribe(ctx.keys.camera("top"), msgs.CameraFrame)
                await ctx.wait_for_actors(["sim"], timeout=60)
                info = await ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo)
                assert info.task == "drawer_closing" and info.subtasks

                frame = await ctx.call("sim", "capture", msgs.CaptureRequest(), msgs.CameraFrame)
                rgb, depth = frame.rgb.to_numpy(), frame.depth.to_numpy()
                assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
                assert depth.shape == (480, 640) and depth.dtype == np.float32
                assert np.isfinite(depth).all() and 0.3 < float(np.median(depth)) < 2.0
                assert np.asarray(frame.extrinsics).shape == (4, 4)
                deadline = time.monotonic() + 5.0
                while frames.latest() is None and time.monotonic() < deadline:
                    await asyncio.sleep(0.05)
                assert frames.latest() is not None and frames.latest().seq == frame.seq

                target = info.subtasks[0].object_unattached or info.subtasks[0].object_grasped
                seg = await ctx.call(
                    "sim", "segment", msgs.SegmentRequest(names=[target]), msgs.SegmentReply
                )
                mask = seg.masks[0].mask.to_numpy()
                assert mask.shape == (480, 640) and mask.sum() > 100
                with pytest.raises(RemoteError) as unknown:
                    await ctx.call(
                        "sim", "segment", msgs.SegmentRequest(names=["unicorn"]), msgs.SegmentReply
                    )
                assert "unicorn" in unknown.value.remote_message
                assert "visible objects" in unknown.value.remote_message

                # A frame captured with its segmentation: the masks of exactly that image.
                kept = await ctx.call(
                    "sim",
                    "capture",
                    msgs.CaptureRequest(segmentation=True, publish=False),
                    msgs.CameraFrame,
                )
                same = await ctx.call(
                    "sim",
                    "segment",
                    msgs.SegmentRequest(names=[target], frame_seq=kept.seq),
                    msgs.SegmentReply,
                )
                kept_mask, now_mask = same.masks[0].mask.to_numpy() > 0, mask > 0
                iou = (kept_mask & now_mask).sum() / (kept_mask | now_mask).sum()
                assert iou > 0.95, f"the same object, the scene about at rest: IoU {iou:.3f}"
                for _ in range(5):  # newer segmented frames push the old one out
                    await ctx.call(
                        "sim",
                        "capture",
                        msgs.CaptureRequest(segmentation=True, publish=False),
                        msgs.CameraFrame,
                    )
                with pytest.raises(RemoteError) as gone:
                    await ctx.call(
                        "sim",
                        "segment",
                        msgs.SegmentRequest(names=[target], frame_seq=kept.seq),
                        msgs.SegmentReply,
                    )
                assert f"frame {kept.seq}" in gone.value.remote_message

                # Segmented in the capture's own render: the masks come with the frame, the
                # same as sim/segment gives for it; the camera stream carries the frame alone.
                both = await ctx.call(
                    "sim", "capture", msgs.CaptureRequest(segment=[target]), msgs.CameraFrame
                )
                (came,) = both.masks
                again = await ctx.call(
                    "sim",
                    "segment",
                    msgs.SegmentRequest(names=[target], frame_seq=both.seq),
                    msgs.SegmentReply,
                )
                assert came.name == target and came.box == again.masks[0].box
                assert came.mask.to_numpy().tolist() == again.masks[0].mask.to_numpy().tolist()
                ys, xs = np.nonzero(came.mask.to_numpy())
                assert came.box == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
                deadline = time.monotonic() + 5.0
                while frames.latest().seq != both.seq and time.monotonic() < deadline:
                    await asyncio.sleep(0.05)
                assert frames.latest().seq == both.seq and not frames.latest().masks
                # One name not visible: no masks, and sim/segment of the frame says why.
                partly = await ctx.call(
                    "sim",
                    "capture",
                    msgs.CaptureRequest(segment=[target, "unicorn"], publish=False),
                    msgs.CameraFrame,
                )
                assert partly.masks == []
                with pytest.raises(RemoteError) as why:
                    await ctx.call(
                        "sim",
                        "segment",
                        msgs.SegmentRequest(names=[target, "unicorn"], frame_seq=partly.seq),
                        msgs.SegmentReply,
                    )
                assert "'unicorn' (unknown)" in why.value.remote_message

                truth = await ctx.call("sim", "truth", msgs.Empty(), msgs.Truth)
                assert truth.task == "drawer_closing" and truth.objects and truth.parts
                check = await ctx.call("sim", "check", msgs.SubtaskIndex(index=0), msgs.CheckReply)
                assert check.success is False
                with pytest.raises(RemoteError, match="out of range"):
                    await ctx.call("sim", "check", msgs.SubtaskIndex(index=9), msgs.CheckReply)

                # State rate: at least 45 Hz over one second of wall time.
                while states.poll() is not None:
                    pass
                await asyncio.sleep(1.0)
                n = 0
                while states.poll() is not None:
                    n += 1
                assert n >= 45, f"{n} states in 1 s"

                # Pose commands at 5 Hz move the fingertip to the target.
                goal = np.array([0.5, 0.1, 0.7])
                for seq in range(1, 26):
                    ctx.publish("robot/command", pose_command(time.time_ns(), seq, goal))
                    await asyncio.sleep(0.2)
                state = states.latest()
                assert np.linalg.norm(np.array(state.ee_position) - goal) < 0.02
                assert not state.holding

                # Commands stop while the target is far away: the watchdog holds the arm.
                ctx.publish("robot/command", pose_command(time.time_ns(), 100, [0.4, -0.2, 0.5]))
                await asyncio.sleep(0.05)
                ctx.publish(
                    "robot/command", pose_command(time.time_ns() - int(2e9), 101, [0.4, -0.2, 0.5])
                )
                await asyncio.sleep(0.7)
                held = states.latest()
                assert held.holding
                await asyncio.sleep(1.0)
                later = states.latest()
                moved = np.linalg.norm(np.array(later.ee_position) - np.array(held.ee_position))
                assert moved < 0.005


def thread_niceness(pid: int) -> list[int]:
    """The niceness of each thread of process ``pid`` (Linux ``/proc``)."""
    values = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        stat = (task / "stat").read_text()
        values.append(int(stat.rsplit(")", 1)[1].split()[16]))  # field 19: nice
    return values


async def _lockstep_run(tmp_path, seed: int, ticks: int) -> tuple[list[float], list[int]]:
    """The final state after ``ticks`` pose commands, and the sim's thread niceness."""
    port, ns, cfg = make(tmp_path, clock="lockstep", seed=seed)
    async with router(port):
        with spawn(group_process(cfg, "world")) as proc:
            clock = LockstepClock()
            async with client_context(port, ns, clock=clock) as ctx:
                ctx.bus.subscribe_keyed(
                    ctx.keys.clock,
                    lambda _k, p: clock.advance(msgs.decode(p, msgs.ClockTick).stamp_ns),
                )
                states = ctx.subscribe("robot/state", msgs.RobotState)
                await ctx.wait_for_actors(["sim"], timeout=60)
                await clock.wait_started()
                start = clock.now_ns()
                for k in range(ticks):
                    t = start + k * 200_000_000
                    await clock.sleep_until_ns(t)
                    goal = [0.45 + 0.01 * k / ticks, 0.05, 0.6]
                    ctx.publish("robot/command", pose_command(t, k + 1, goal))
                await clock.sleep_until_ns(start + ticks * 200_000_000)
                await asyncio.sleep(0.2)
                final = states.latest()
                assert final.stamp_ns == start + ticks * 200_000_000
                return final.joint_positions + final.ee_position, thread_niceness(proc.pid)


async def test_lockstep_is_deterministic(tmp_path):
    started = time.monotonic()
    first, niceness = await _lockstep_run(tmp_path, seed=3, ticks=30)
    second, _ = await _lockstep_run(tmp_path, seed=3, ticks=30)
    assert first == second
    assert time.monotonic() - started < 60
    # The physics stepped on its own thread, nicer than the rest (lockstep_physics_nice 10).
    base = min(niceness)
    assert niceness.count(min(19, base + 10)) == 1, niceness
