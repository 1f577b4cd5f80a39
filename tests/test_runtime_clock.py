"""The runtime clock: lockstep time driven by a toy time source, and realtime sleeping."""

from __future__ import annotations

import asyncio
import time

from moka_rt import msgs
from moka_rt.runtime import LockstepClock, LockstepDriver, RealtimeClock
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)
from tests.toy_actors import Tick

PERIOD_NS = 200_000_000


async def test_lockstep_clock_wakes_sleepers_in_order():
    clock = LockstepClock()
    woken: list[int] = []

    async def sleeper(t: int) -> None:
        await clock.sleep_until_ns(t)
        woken.append(t)

    tasks = [asyncio.create_task(sleeper(t)) for t in (300, 100, 200)]
    await asyncio.sleep(0)
    clock.advance(150)
    await asyncio.sleep(0)
    assert woken == [100]
    clock.advance(120)  # time never goes back
    assert clock.now_ns() == 150
    clock.advance(400)
    await asyncio.gather(*tasks)
    assert woken == [100, 200, 300]


async def test_realtime_clock_sleeps_on_wall_time():
    clock = RealtimeClock()
    start = time.monotonic()
    await clock.sleep_until_ns(clock.now_ns() + 50_000_000)
    assert 0.045 <= time.monotonic() - start < 0.5


async def _drive(ctx, commands, periods: int, barrier_timeout_s: float) -> LockstepDriver:
    async def barrier(t: int) -> None:
        while True:
            latest = commands.latest()
            if latest is not None and latest.stamp_ns >= t:
                return
            await commands.wait()

    async def advance(_start: int, _end: int) -> None:
        await asyncio.sleep(0)

    driver = LockstepDriver(
        period_ns=PERIOD_NS,
        publish_tick=lambda t, seq: ctx.publish(
            ctx.keys.clock, msgs.ClockTick(stamp_ns=t, seq=seq, period_ns=PERIOD_NS)
        ),
        advance=advance,
        barrier=barrier,
        barrier_timeout_s=barrier_timeout_s,
    )
    await driver.run(until_ns=periods * PERIOD_NS)
    return driver


async def test_lockstep_runs_faster_than_realtime_with_one_command_per_period(tmp_path):
    port = free_port()
    ns = f"c{port}"
    cfg = write_config(
        tmp_path / "c.toml",
        f"""
        [runtime]
        namespace = "{ns}"
        listen = ["tcp/127.0.0.1:{port}"]
        clock = "lockstep"
        [groups.control]
        actors = ["ticker"]
        classes = {{ ticker = "tests.toy_actors:Ticker" }}
    """,
    )
    async with router(port):
        with spawn(group_process(cfg, "control")) as proc:
            async with client_context(port, ns, name="timesource") as ctx:
                commands = ctx.subscribe("toy/cmd", Tick, queue=1000)
                log = ctx.subscribe("toy/cmd", Tick, queue=1000)
                await ctx.wait_for_actors(["ticker"], timeout=20)
                started = time.monotonic()
                driver = await _drive(ctx, commands, periods=100, barrier_timeout_s=5.0)
                wall = time.monotonic() - started
                assert driver.barrier_timeouts == 0
                sim_seconds = 100 * PERIOD_NS / 1e9
                assert wall < sim_seconds / 4, f"{sim_seconds} s of runtime took {wall:.1f} s"
                await asyncio.sleep(0.2)
                stamps = []
                while (m := log.poll()) is not None:
                    stamps.append(m.stamp_ns)
                assert stamps[:100] == [i * PERIOD_NS for i in range(100)]
                # The controller dies: time still advances, one barrier timeout per period.
                proc.kill()
                proc.wait()
                driver2 = LockstepDriver(
                    period_ns=PERIOD_NS,
                    publish_tick=lambda t, s: None,
                    advance=lambda a, b: asyncio.sleep(0),
                    barrier=lambda t: asyncio.Event().wait(),
                    barrier_timeout_s=0.05,
                    start_ns=driver.now_ns,
                )
                await driver2.run(until_ns=driver.now_ns + 3 * PERIOD_NS)
                assert driver2.barrier_timeouts == 3


async def test_lockstep_repeats_a_tick_while_its_barrier_waits():
    """A process that missed the tick (it subscribed late) gets it again and meets the barrier
    long before the timeout."""
    published: list[tuple[int, int]] = []
    met = asyncio.Event()

    def publish(t: int, seq: int) -> None:
        published.append((t, seq))
        if len(published) == 3:
            met.set()

    driver = LockstepDriver(
        period_ns=PERIOD_NS,
        publish_tick=publish,
        advance=lambda a, b: asyncio.sleep(0),
        barrier=lambda t: met.wait(),
        barrier_timeout_s=5.0,
        repeat_tick_s=0.02,
    )
    started = time.monotonic()
    await driver.step()
    assert time.monotonic() - started < 1.0
    assert published == [(0, 0)] * 3
    assert (driver.barrier_timeouts, driver.now_ns, driver.seq) == (0, PERIOD_NS, 1)
