"""The controller and the sim in lockstep, across processes: ground-truth affordances executed
through ``controller/execute`` make the task predicates true; cancelling stops the arm."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.motion.affordance import Affordance3D
from moka_rt.motion.path import plan_path
from moka_rt.motion.wire import path_to_msgs
from moka_rt.sim.wire import ground_truth_affordance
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

[groups.control]
actors = ["controller"]

[sim]
task = "{task}"
seed = {seed}
"""

SAFE_Z = 0.75


async def _start_execute(ctx, path):
    """The ``controller/execute`` goal of ``path``, started."""
    return await ctx.start_goal(
        "controller",
        "execute",
        msgs.ExecuteRequest(path=path_to_msgs(path), label="test"),
        result_type=msgs.MotionResult,
        progress_type=msgs.MotionProgress,
    )


async def _execute(ctx, path) -> msgs.MotionResult:
    return await (await _start_execute(ctx, path)).result(timeout=120)


async def _plan(ctx, index: int):
    gt = ground_truth_affordance(
        await ctx.call("sim", "ground_truth", msgs.SubtaskIndex(index=index), msgs.GroundTruth)
    )
    affordance = Affordance3D.from_ground_truth(gt)
    grasp = affordance.known_grasp() if affordance.grasp is not None else None
    return plan_path(affordance, grasp, safe_z=SAFE_Z)


@pytest.mark.parametrize(("task", "seed"), [("drawer_closing", 0), ("gift_preparation", 0)])
async def test_ground_truth_affordances_solve_the_task(tmp_path, task, seed):
    port = free_port()
    ns = f"k{port}"
    cfg = write_config(tmp_path / "c.toml", CONFIG.format(ns=ns, port=port, task=task, seed=seed))
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "control")):
            async with client_context(port, ns) as ctx:
                await ctx.wait_for_actors(["sim", "controller"], timeout=60)
                info = await ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo)
                for index in range(len(info.subtasks)):
                    check = await ctx.call(
                        "sim", "check", msgs.SubtaskIndex(index=index), msgs.CheckReply
                    )
                    assert not check.success
                    result = await _execute(ctx, await _plan(ctx, index))
                    assert result.status == "succeeded", result.reason
                    goal = await ctx.start_goal(
                        "controller",
                        "neutral",
                        msgs.NeutralRequest(safe_z=SAFE_Z),
                        result_type=msgs.MotionResult,
                    )
                    assert (await goal.result(timeout=60)).status == "succeeded"
                    check = await ctx.call(
                        "sim", "check", msgs.SubtaskIndex(index=index), msgs.CheckReply
                    )
                    assert check.success, f"{task} subtask {index} predicate false"


async def test_cancelling_a_goal_stops_the_arm(tmp_path):
    port = free_port()
    ns = f"k{port}"
    cfg = write_config(
        tmp_path / "c.toml", CONFIG.format(ns=ns, port=port, task="drawer_closing", seed=0)
    )
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "control")):
            async with client_context(port, ns) as ctx:
                states = ctx.subscribe("robot/state", msgs.RobotState)
                await ctx.wait_for_actors(["sim", "controller"], timeout=60)
                path = await _plan(ctx, 0)
                goal = await _start_execute(ctx, path)
                async for progress in goal.progress():
                    if progress.progress > 0.2:
                        break
                await goal.cancel()
                with pytest.raises(Exception, match="cancelled"):
                    await goal.result(timeout=10)
                await asyncio.sleep(1.0)
                before = np.array(states.latest().ee_position)
                await asyncio.sleep(2.0)
                after = np.array(states.latest().ee_position)
                assert np.linalg.norm(after - before) < 0.005
                check = await ctx.call("sim", "check", msgs.SubtaskIndex(index=0), msgs.CheckReply)
                assert not check.success


def _stamps(ticks) -> set[int]:
    """The stamps of the ticks received so far (a tick repeated while its barrier waits is one)."""
    stamps = set()
    while (tick := ticks.poll()) is not None:
        stamps.add(tick.stamp_ns)
    return stamps


IDLE_GAP_S = 4.0
"""``lockstep_idle_speed = 0.05``: an idle tick at most every 4 s of wall time."""


async def test_idle_ticks_stand_by_and_a_goal_goes_at_once(tmp_path):
    port = free_port()
    ns = f"k{port}"
    text = CONFIG.format(ns=ns, port=port, task="drawer_closing", seed=0)
    # The sim's barrier waits out the stand-by instead of stepping on without a command.
    text += "barrier_timeout_s = 30.0\n\n[controller]\nlockstep_idle_speed = 0.05\n"
    cfg = write_config(tmp_path / "c.toml", text)
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "control")):
            async with client_context(port, ns) as ctx:
                ticks = ctx.subscribe("clock", msgs.ClockTick, queue=256)
                await ctx.wait_for_actors(["sim", "controller"], timeout=60)
                first = (await ticks.next(timeout=30)).stamp_ns
                # Idle: the world stands by (as fast as the CPU allows would be dozens).
                await asyncio.sleep(6.0)
                idle = _stamps(ticks) | {first}
                assert len(idle) <= 4, f"{len(idle)} idle ticks in 6 s at one per 4 s"
                # A goal in the middle of a stand-by starts at once, and a motion's ticks are
                # not paced: each comes long before the next idle tick would be due.
                path = await _plan(ctx, 0)
                last = await next_tick(ticks, max(idle | _stamps(ticks)))
                await asyncio.sleep(0.5)
                loop = asyncio.get_running_loop()
                start = loop.time()
                goal = await _start_execute(ctx, path)
                first_moved = await next_tick(ticks, last)
                started = loop.time() - start
                result = await goal.result(timeout=120)
                wall = loop.time() - start
                assert result.status == "succeeded", result.reason
                assert started < IDLE_GAP_S - 1.0, f"the next tick came after {started:.1f} s"
                moved = len(_stamps(ticks) | {first_moved})
                assert moved >= 10, f"the drawer's push took {moved} ticks"
                assert wall < moved * IDLE_GAP_S / 4, (
                    f"{moved} ticks of motion took {wall:.1f} s: paced like idle ticks"
                )
