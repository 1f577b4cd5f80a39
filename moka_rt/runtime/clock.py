"""The runtime clock (DESIGN.md section 5): every actor sleeps on it, never on ``time.sleep``.

``realtime`` is the wall clock. In ``lockstep`` the time source (the simulator) publishes
``<ns>/clock`` ticks and advances one period only once the period's barrier is met (the
controller's command for that period has arrived), as fast as the CPU allows; every other
process follows the ticks it receives.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable

NS_PER_S = 1_000_000_000


class Clock(ABC):
    """Runtime time in nanoseconds, and sleeping on it."""

    mode: str

    @abstractmethod
    def now_ns(self) -> int:
        """The current runtime time."""

    @abstractmethod
    async def sleep_until_ns(self, deadline_ns: int) -> None:
        """Return once the runtime time has reached ``deadline_ns``."""

    def now(self) -> float:
        """The current runtime time in seconds."""
        return self.now_ns() / NS_PER_S

    async def sleep(self, seconds: float) -> None:
        await self.sleep_until_ns(self.now_ns() + int(seconds * NS_PER_S))


class RealtimeClock(Clock):
    """Wall-clock time (``time.time_ns``), shared by processes and machines."""

    mode = "realtime"

    def now_ns(self) -> int:
        return time.time_ns()

    async def sleep_until_ns(self, deadline_ns: int) -> None:
        while True:
            remaining = deadline_ns - time.time_ns()
            if remaining <= 0:
                return
            await asyncio.sleep(remaining / NS_PER_S)


class LockstepClock(Clock):
    """Time that moves only when :meth:`advance` is called (by received ``<ns>/clock`` ticks).

    Before the first tick the time is 0 and ``started`` is False.
    """

    mode = "lockstep"

    def __init__(self) -> None:
        self._now_ns = 0
        self.started = False
        self._waiters: list[tuple[int, int, asyncio.Future[None]]] = []
        self._order = itertools.count()
        self._advanced = asyncio.Event()

    def now_ns(self) -> int:
        return self._now_ns

    def advance(self, stamp_ns: int) -> None:
        """Move time forward to ``stamp_ns`` (ignored if it is not ahead) and wake sleepers."""
        self.started = True
        if stamp_ns < self._now_ns:
            return
        self._now_ns = stamp_ns
        while self._waiters and self._waiters[0][0] <= stamp_ns:
            _, _, future = heapq.heappop(self._waiters)
            if not future.done():
                future.set_result(None)
        self._advanced.set()
        self._advanced.clear()

    async def sleep_until_ns(self, deadline_ns: int) -> None:
        if deadline_ns <= self._now_ns:
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._waiters, (deadline_ns, next(self._order), future))
        await future

    async def wait_started(self) -> None:
        while not self.started:
            await self._advanced.wait()


class LockstepDriver:
    """The time source of a lockstep runtime.

    Each period: publish the tick for ``t`` (``publish_tick``), wait for the period's barrier
    (``barrier(t)``, e.g. the controller's command stamped ``t``; after ``barrier_timeout_s`` of
    wall time the period runs anyway, so a dead controller cannot freeze the world, and the
    robot's watchdog holds it still), then advance the world (``advance(t, t + period)``).
    While the barrier waits, the tick is published again every ``repeat_tick_s``: a process
    that subscribed after the tick went out (an actor still starting) gets it and can meet the
    barrier, instead of the period waiting out the whole timeout.
    """

    def __init__(
        self,
        *,
        period_ns: int,
        publish_tick: Callable[[int, int], None],
        advance: Callable[[int, int], Awaitable[None]],
        barrier: Callable[[int], Awaitable[None]],
        barrier_timeout_s: float = 2.0,
        start_ns: int = 0,
        repeat_tick_s: float = 1.0,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"lockstep period must be positive, got {period_ns} ns")
        self.period_ns = period_ns
        self._publish_tick = publish_tick
        self._advance = advance
        self._barrier = barrier
        self.barrier_timeout_s = barrier_timeout_s
        self.repeat_tick_s = repeat_tick_s
        self.now_ns = start_ns
        self.seq = 0
        self.barrier_timeouts = 0

    async def step(self) -> None:
        """Run one period."""
        self._publish_tick(self.now_ns, self.seq)
        barrier = asyncio.ensure_future(self._barrier(self.now_ns))
        deadline = time.monotonic() + self.barrier_timeout_s
        try:
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.barrier_timeouts += 1
                    break
                done, _ = await asyncio.wait({barrier}, timeout=min(remaining, self.repeat_tick_s))
                if done:
                    barrier.result()
                    break
                self._publish_tick(self.now_ns, self.seq)
        finally:
            barrier.cancel()
        end = self.now_ns + self.period_ns
        await self._advance(self.now_ns, end)
        self.now_ns = end
        self.seq += 1

    async def run(self, until_ns: int | None = None) -> None:
        while until_ns is None or self.now_ns < until_ns:
            await self.step()
