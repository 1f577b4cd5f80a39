"""Integration tests of calls, pub/sub and goals between processes over real Zenoh."""

from __future__ import annotations

import asyncio
import time

import pytest

from moka_rt import msgs
from moka_rt.runtime import CallTimeout, GoalError, NoSuchActor, RemoteError
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)
from tests.toy_actors import Beat, Count, Progress, Stats, Text

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000

[groups.a]
actors = ["echo"]
classes = {{ echo = "tests.toy_actors:Echo" }}

[groups.b]
actors = ["echo2"]
classes = {{ echo2 = "tests.toy_actors:Echo" }}

[echo]
prefix = "a:"

[echo2]
prefix = "b:"
"""


@pytest.fixture
def two_groups(tmp_path):
    port = free_port()
    ns = f"t{port}"
    cfg = write_config(tmp_path / "rt.toml", CONFIG.format(ns=ns, port=port))
    return port, ns, cfg


async def wait_alive(ctx, names, timeout=20.0):
    await ctx.wait_for_actors(names, timeout=timeout)


async def test_two_processes_publish_and_call(two_groups):
    port, ns, cfg = two_groups
    async with router(port):
        with spawn(group_process(cfg, "a")), spawn(group_process(cfg, "b")):
            async with client_context(port, ns) as ctx:
                beats = ctx.subscribe("toy/beat", Beat, queue=64)
                await wait_alive(ctx, ["echo", "echo2"])
                assert (await ctx.call("echo", "echo", Text("x"), Text)).text == "a:x"
                assert (await ctx.call("echo2", "echo", Text("y"), Text)).text == "b:y"
                pids = set()
                deadline = time.monotonic() + 10
                while len(pids) < 2 and time.monotonic() < deadline:
                    pids.add((await beats.next(timeout=5)).pid)
                assert len(pids) == 2, "heartbeats from both processes"
                info_a = await ctx.call("echo", "_info", msgs.Empty(), msgs.ActorInfo)
                info_b = await ctx.call("echo2", "_info", msgs.Empty(), msgs.ActorInfo)
                assert info_a.pid != info_b.pid
                assert {"echo", "fail", "slow", "count"} <= set(info_a.methods)
                for i in range(5):
                    ctx.publish("toy/in", Text(f"m{i}"))
                await asyncio.sleep(0.3)
                stats = await ctx.call("echo", "stats", msgs.Empty(), Stats)
                assert stats.received == 5 and stats.last == "m4"


async def test_call_errors_are_typed(two_groups):
    port, ns, cfg = two_groups
    async with router(port):
        with spawn(group_process(cfg, "a")):
            async with client_context(port, ns) as ctx:
                await wait_alive(ctx, ["echo"])
                started = time.monotonic()
                with pytest.raises(CallTimeout):
                    await ctx.call("echo", "slow", Count(n=1, delay_s=3.0), Text, timeout=0.5)
                assert time.monotonic() - started < 2.0
                started = time.monotonic()
                with pytest.raises(NoSuchActor) as missing:
                    await ctx.call("nobody", "echo", Text("x"), Text, timeout=3.0)
                assert time.monotonic() - started < 1.5
                assert "nobody" in str(missing.value)
                with pytest.raises(RemoteError) as remote:
                    await ctx.call("echo", "fail", Text("bad"), Text)
                assert remote.value.remote_type == "ValueError"
                assert "refusing 'bad'" in remote.value.remote_message
                with pytest.raises(RemoteError) as nomethod:
                    await ctx.call("echo", "nope", Text("x"), Text)
                assert nomethod.value.remote_type == "NoSuchMethod"
                assert "echo" in nomethod.value.remote_message
                with pytest.raises(RemoteError) as badreq:
                    await ctx.call("echo", "echo", Count(n=3), Text)
                assert badreq.value.remote_type == "BadRequest"
                # The actor is still fine after all that.
                assert (await ctx.call("echo", "echo", Text("ok"), Text)).text == "a:ok"


async def test_garbage_bytes_are_dropped_and_counted(two_groups):
    port, ns, cfg = two_groups
    async with router(port):
        with spawn(group_process(cfg, "a")):
            async with client_context(port, ns) as ctx:
                await wait_alive(ctx, ["echo"])
                key = ctx.keys.absolute("toy/in")
                for garbage in (b"", b"\xff\x00garbage", b"\x93\x01\x02\x03", bytes(range(256))):
                    ctx.bus.put(key, garbage)
                ctx.publish("toy/in", Text("after"))
                await asyncio.sleep(0.3)
                stats = await ctx.call("echo", "stats", msgs.Empty(), Stats)
                assert stats.decode_errors == 4
                assert stats.received == 1 and stats.last == "after"


async def test_goal_progress_result_and_cancel(two_groups):
    port, ns, cfg = two_groups
    async with router(port):
        with spawn(group_process(cfg, "a")):
            async with client_context(port, ns) as ctx:
                await wait_alive(ctx, ["echo"])
                goal = await ctx.start_goal(
                    "echo",
                    "count",
                    Count(n=5, delay_s=0.02),
                    result_type=Text,
                    progress_type=Progress,
                )
                seen = [p.done async for p in goal.progress()]
                assert (await goal.result(timeout=5)).text == "counted 5"
                assert seen and seen[-1] == 5 and seen == sorted(seen)

                goal = await ctx.start_goal(
                    "echo",
                    "count",
                    Count(n=1000, delay_s=0.01),
                    result_type=Text,
                    progress_type=Progress,
                )
                await asyncio.sleep(0.2)
                await goal.cancel()
                with pytest.raises(GoalError) as ended:
                    await goal.result(timeout=2)
                assert ended.value.status == "cancelled"
                assert goal.latest_progress is not None and goal.latest_progress.done < 1000


async def test_goal_lost_when_actor_dies(two_groups):
    port, ns, cfg = two_groups
    async with router(port, lease_ms=1000):
        with spawn(group_process(cfg, "a")) as proc:
            async with client_context(port, ns) as ctx:
                await wait_alive(ctx, ["echo"])
                goal = await ctx.start_goal(
                    "echo",
                    "count",
                    Count(n=1000, delay_s=0.01),
                    result_type=Text,
                    progress_type=Progress,
                )
                await asyncio.sleep(0.2)
                proc.kill()
                with pytest.raises(GoalError) as lost:
                    await goal.result(timeout=5)
                assert lost.value.status == "lost"


async def test_queued_subscriber_drops_under_overload(tmp_path):
    port = free_port()
    async with (
        router(port),
        client_context(port, "q") as pub,
        client_context(port, "q", name="sub") as sub_ctx,
    ):
        sub = sub_ctx.subscribe("load", Text, queue=10)
        await asyncio.sleep(0.3)
        for i in range(500):
            pub.publish("load", Text(f"{i}"))
        deadline = time.monotonic() + 5
        while sub.received < 500 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        assert sub.received == 500
        assert sub.dropped == 490
        got = [sub.poll() for _ in range(10)]
        assert [m.text for m in got] == [str(i) for i in range(490, 500)]
        assert sub.poll() is None
        assert sub_ctx.metrics_snapshot()["sub.load.dropped"] == 490


async def test_latest_wins_subscriber(tmp_path):
    port = free_port()
    async with (
        router(port),
        client_context(port, "l") as pub,
        client_context(port, "l", name="sub") as sub_ctx,
    ):
        sub = sub_ctx.subscribe("state", Text)
        assert sub.latest() is None
        await asyncio.sleep(0.3)
        for i in range(50):
            pub.publish("state", Text(f"{i}"))
        await asyncio.sleep(0.3)
        assert sub.latest().text == "49"
        assert sub.latest().text == "49"
        assert sub.dropped == 0
