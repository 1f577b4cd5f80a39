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


async def _execute(ctx, path) -> msgs.MotionResult:
    goal = await ctx.start_goal(
        "controller",
        "execute",
        msgs.ExecuteRequest(path=path_to_msgs(path), label="test"),
        result_type=msgs.MotionResult,
        progress_type=msgs.MotionProgress,
    )
    return await goal.result(timeout=120)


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
                goal = await ctx.start_goal(
                    "controller",
                    "execute",
                    msgs.ExecuteRequest(path=path_to_msgs(path)),
                    result_type=msgs.MotionResult,
                    progress_type=msgs.MotionProgress,
                )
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
