"""Fuzzing the running actors over real Zenoh: random, mutated, truncated, wrong-typed, empty,
huge and deeply nested payloads on every key an actor subscribes to and every method it serves
(both taken from the actors' contexts, so a new key is fuzzed without editing this file).

No actor dies; every bad payload is dropped and counted; every bad request gets an error reply;
garbage on ``robot/command`` never moves the arm.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import pytest_asyncio

from moka_rt import msgs
from moka_rt.dataset.messages import RecorderStatus
from tests.fuzz_harness import (
    ACTORS,
    DEEP_ALONE,
    UNKNOWN_METHODS,
    FuzzReport,
    fuzz_methods,
    fuzz_robot_command,
    fuzz_subscriptions,
    running_runtime,
    served_methods,
    subscribed_keys,
)
from tests.kernel_harness import free_port

pytestmark = pytest.mark.asyncio(loop_scope="module")

PER_KEY = 200


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def rt(tmp_path_factory):
    async with running_runtime(tmp_path_factory.mktemp("fuzz"), free_port()) as runtime:
        yield runtime


async def test_the_fuzzed_keys_are_found_in_the_running_actors(rt):
    subs = {t.key: sorted(a for a, _ in t.subscriptions) for t in subscribed_keys(rt.contexts)}
    keys = rt.client.keys
    assert subs[keys.robot_command] == ["recorder", "sim"]
    assert subs[keys.robot_state] == ["controller", "orchestrator", "recorder"]
    served = {m.key: m for _, m in served_methods(rt.contexts)}
    assert served[keys.rpc("controller", "execute")].goal
    assert served[keys.rpc("sim", "capture")].request_type is msgs.CaptureRequest
    for actor in ACTORS:
        assert keys.rpc(actor, "_info") in served


async def test_bad_payloads_on_subscribed_keys_are_dropped_and_counted(rt):
    report = FuzzReport()
    counts = await fuzz_subscriptions(rt, np.random.default_rng(1), PER_KEY, report)
    assert not report.problems, "\n".join(report.problems)
    assert counts and rt.failures() == []
    # The controller reads robot/state every tick: some of the bad states reached it.
    start, after, bad = counts[("controller", rt.client.keys.robot_state)]
    assert bad > 0.8 * PER_KEY
    assert after.decode_errors > start.decode_errors
    controller = rt.contexts["controller"]
    sub_errors = sum(s.decode_errors for s in controller.subscriptions)
    assert controller.metrics_snapshot()["decode_errors"] == sub_errors


async def test_garbage_on_robot_command_is_dropped_and_never_moves_the_arm(rt):
    report = FuzzReport()
    result = await fuzz_robot_command(rt, np.random.default_rng(2), PER_KEY, report)
    assert not report.problems, "\n".join(report.problems)
    assert rt.failures() == []
    start, after, bad = result["counts"][("sim", rt.client.keys.robot_command)]
    assert bad > 0.8 * PER_KEY and after.decode_errors - start.decode_errors >= DEEP_ALONE
    assert result["crafted"] >= 18
    assert 0 < result["rejected"] <= result["crafted"]
    assert result["moved_m"] < 0.003, result
    assert result["joint_change_rad"] < 0.01, result


async def test_bad_requests_get_an_error_reply_and_are_counted(rt):
    def counts(name: str) -> dict[str, float]:
        return {n: c.metrics_snapshot().get(name, 0) for n, c in rt.contexts.items()}

    bad_before, unknown_before = counts("bad_requests"), counts("unknown_methods")
    report = FuzzReport()
    sent = await fuzz_methods(rt, np.random.default_rng(3), PER_KEY, report)
    assert not report.problems, "\n".join(report.problems[:20])
    assert report.error_replies == report.sent
    bad, unknown = counts("bad_requests"), counts("unknown_methods")
    for name in rt.contexts:
        assert bad[name] - bad_before[name] == sent[name], name
        assert unknown[name] - unknown_before[name] == UNKNOWN_METHODS, name
    assert rt.failures() == []


async def test_every_actor_is_alive_and_answers_after_the_fuzzing(rt):
    assert rt.failures() == []
    ctx = rt.client
    await ctx.wait_for_actors(list(ACTORS), timeout=5)
    for actor in ACTORS:
        info = await ctx.call(actor, "_info", msgs.Empty(), msgs.ActorInfo, timeout=10)
        assert info.name == actor
    truth = await ctx.call("sim", "truth", msgs.Empty(), msgs.Truth, timeout=10)
    assert truth.task == "drawer_closing"
    await ctx.call("controller", "reset_stats", msgs.Empty(), msgs.Empty, timeout=10)
    marks = await ctx.call("perception", "marks", msgs.MarksRequest(), msgs.MarksReply, timeout=30)
    assert marks.markset.tiles
    depth = np.full((64, 64), 1.0, np.float32)
    depth[24:40, 28:36] = 0.95
    grasp = msgs.GraspRequest(
        depth=msgs.Array.from_numpy(depth),
        intrinsics=[[200.0, 0, 32.0], [0, 200.0, 32.0], [0, 0, 1]],
        extrinsics=[[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]],
        box=[20, 16, 44, 48],
    )
    assert isinstance(
        await ctx.call("grasping", "propose", grasp, msgs.GraspReply, timeout=30), msgs.GraspReply
    )
    png = cv2.imencode(".png", np.zeros((32, 32, 3), np.uint8))[1].tobytes()
    goal = await ctx.start_goal(
        "reasoning",
        "plan",
        msgs.PlanRequest(instruction="Close the drawer.", image_png=png),
        result_type=msgs.PlanAnswer,
    )
    plan = await goal.result(timeout=30)
    assert plan.subtasks and not plan.error
    status = await ctx.call(
        "orchestrator", "_goal_status", msgs.GoalCancel(goal_id="x"), msgs.GoalUpdate
    )
    assert status.status == "unknown"
    assert not (await ctx.call("recorder", "status", msgs.Empty(), RecorderStatus)).recording
    assert rt.failures() == []
