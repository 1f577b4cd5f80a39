"""The recorder and the sim in lockstep, across processes: a scripted run driven by the test
becomes a dataset episode whose frames, states and actions read back aligned; a failed episode
is dropped."""

from __future__ import annotations

import numpy as np

from moka_rt import msgs
from moka_rt.dataset import DatasetReader
from moka_rt.dataset.messages import BeginEpisode, EndEpisode, RecorderStatus, SubtaskStart
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    next_tick,
    router,
    spawn,
    write_config,
)

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
clock = "lockstep"
lease_ms = 1000

[groups.world]
actors = ["sim"]

[groups.rec]
actors = ["recorder"]

[sim]
task = "drawer_closing"
width = 320
height = 240

[recorder]
root = "{root}"
width = 160
height = 120
"""
STEP = 0.01
GRIPPER = 0.05


async def _sampled(acks, stamp: int) -> None:
    while (await acks.next(timeout=30)).stamp_ns < stamp:
        pass


def _twist_zero(stamp: int, seq: int) -> msgs.RobotCommand:
    return msgs.RobotCommand(
        stamp_ns=stamp, seq=seq, mode="twist", linear=[0, 0, 0], angular=[0, 0, 0], gripper=0.08
    )


async def test_a_scripted_lockstep_run_is_recorded_aligned(tmp_path):
    port = free_port()
    ns = f"k{port}"
    root = tmp_path / "demos"
    cfg = write_config(tmp_path / "c.toml", CONFIG.format(ns=ns, port=port, root=root))
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "rec")):
            async with client_context(port, ns) as ctx:
                ticks = ctx.subscribe("clock", msgs.ClockTick, queue=64)
                tick = -1
                acks = ctx.subscribe("recorder/sampled", msgs.ClockTick, queue=64)
                states = ctx.subscribe("robot/state", msgs.RobotState)
                await ctx.wait_for_actors(["sim", "recorder"], timeout=60)
                seq = 0
                for _ in range(2):
                    seq += 1
                    tick = await next_tick(ticks, tick)
                    ctx.publish("robot/command", _twist_zero(tick, seq))
                begin = BeginEpisode(task="drawer_closing", instruction="close the drawer", seed=0)
                await ctx.call("recorder", "begin", begin, RecorderStatus, timeout=10)
                start = states.latest()
                p0 = np.array(start.ee_position)
                for k in range(12):
                    tick = await next_tick(ticks, tick)
                    if k > 0:
                        await _sampled(acks, tick)
                    if k == 5:
                        # After tick 5 was sampled, before the world steps on: ticks 6.. are
                        # the second subtask.
                        sub = SubtaskStart(index=1, instruction="push it")
                        await ctx.call("recorder", "subtask", sub, RecorderStatus, timeout=10)
                    seq += 1
                    target = p0 + np.array([STEP * k, 0, 0])
                    ctx.publish(
                        "robot/command",
                        msgs.RobotCommand(
                            stamp_ns=tick,
                            seq=seq,
                            mode="pose",
                            position=target.tolist(),
                            quaternion=list(start.ee_quaternion),
                            gripper=GRIPPER,
                        ),
                    )
                kept = await ctx.call(
                    "recorder", "end", EndEpisode(success=True), RecorderStatus, timeout=30
                )
                assert kept.kept and kept.episode_index == 0 and kept.frames >= 11
                await ctx.call("recorder", "begin", begin, RecorderStatus, timeout=10)
                for _ in range(3):
                    tick = await next_tick(ticks, tick)
                    await _sampled(acks, tick)
                    seq += 1
                    ctx.publish("robot/command", _twist_zero(tick, seq))
                dropped = await ctx.call(
                    "recorder", "end", EndEpisode(success=False), RecorderStatus, timeout=30
                )
                assert not dropped.kept and dropped.episodes == 1

    reader = DatasetReader(root)
    assert len(reader) == 1 and reader.tasks == ["close the drawer"]
    episode = reader.episode(0)
    assert episode.meta.length == kept.frames and episode.meta.subtasks == ("push it",)
    for camera in ("top", "front", "wrist"):
        frames = episode.images[camera]
        assert frames.shape == (kept.frames, 120, 160, 3) and frames.std() > 5
    # Each frame's action takes its measured fingertip to the pose commanded at its tick: the
    # targets are p0 + k * STEP along x, one per tick, in order.
    targets = episode.state[:, 0] + episode.action[:, 0] * 0.2
    ticks_of_frames = np.round((targets - p0[0]) / STEP)
    np.testing.assert_allclose(targets, p0[0] + ticks_of_frames * STEP, atol=1e-4)
    np.testing.assert_array_equal(np.diff(ticks_of_frames), 1)
    np.testing.assert_allclose(episode.action[:, 6], GRIPPER)
    assert episode.state[-1, 0] - episode.state[0, 0] > 0.05
    first_of_subtask_1 = int(np.argmax(episode.subtask_index == 1))
    assert ticks_of_frames[first_of_subtask_1] == 6
    assert set(episode.subtask_index[:first_of_subtask_1]) == {0}
