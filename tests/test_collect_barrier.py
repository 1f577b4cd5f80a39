"""The sim's lockstep barrier with ``lockstep_wait_for``: a period waits for the command and for
each acknowledging key's tick (the recorder's frames), and an idle key (no acknowledgement of
the previous tick) is not waited for."""

from __future__ import annotations

import asyncio
import itertools
import time

from moka_rt import msgs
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

[sim]
task = "drawer_closing"
width = 160
height = 120
barrier_timeout_s = {timeout}
lockstep_wait_for = ["probe/sampled"]
"""
TIMEOUT_S = 1.5
PERIOD_NS = 200_000_000


def hold(stamp: int, seq: int) -> msgs.RobotCommand:
    return msgs.RobotCommand(
        stamp_ns=stamp, seq=seq, mode="twist", linear=[0, 0, 0], angular=[0, 0, 0], gripper=0.08
    )


async def test_the_period_waits_for_an_active_acknowledging_key_only(tmp_path):
    port = free_port()
    ns = f"b{port}"
    cfg = write_config(tmp_path / "c.toml", CONFIG.format(ns=ns, port=port, timeout=TIMEOUT_S))
    async with router(port):
        with spawn(group_process(cfg, "world")):
            async with client_context(port, ns) as ctx:
                ticks = ctx.subscribe("clock", msgs.ClockTick, queue=64)
                states = ctx.subscribe("robot/state", msgs.RobotState)
                await ctx.wait_for_actors(["sim"], timeout=60)
                seq = 0
                last = -1

                async def tick() -> tuple[int, float]:
                    nonlocal seq, last
                    stamp = last = await next_tick(ticks, last)
                    seq += 1
                    ctx.publish("robot/command", hold(stamp, seq))
                    return stamp, time.monotonic()

                def ack(stamp: int) -> None:
                    ctx.publish("probe/sampled", msgs.ClockTick(stamp_ns=stamp, seq=seq))

                # Never acknowledged: idle, the ticks flow on the command alone.
                idle = [await tick() for _ in range(4)]
                # Acknowledged at once: active, still fast.
                for _ in range(3):
                    stamp, _ = await tick()
                    ack(stamp)
                # Acknowledged late: the world stays at the tick until the acknowledgement.
                held, _ = await tick()
                await asyncio.sleep(0.6)
                waited = states.latest().stamp_ns
                ack(held)
                after_ack, _ = await tick()
                ack(after_ack)
                # Active, then silent: one barrier timeout, then idle again and fast.
                silent, t_silent = await tick()
                dropped, t_dropped = await tick()
                again, t_again = await tick()

    gaps = [b[1] - a[1] for a, b in itertools.pairwise(idle)]
    assert max(gaps) < 1.0, gaps
    assert waited == held, "the world stepped past the tick before its acknowledgement"
    assert after_ack == held + PERIOD_NS
    assert silent == after_ack + PERIOD_NS and dropped == silent + PERIOD_NS
    assert TIMEOUT_S - 0.1 < t_dropped - t_silent < TIMEOUT_S + 1.0
    assert again == dropped + PERIOD_NS and t_again - t_dropped < 1.0
