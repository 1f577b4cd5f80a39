"""Small actors for the kernel's integration tests (not part of the product)."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import msgspec

from moka_rt.runtime import Actor, GoalContext, JobResult, LockstepClock


class Text(msgspec.Struct):
    text: str


class Count(msgspec.Struct):
    n: int
    delay_s: float = 0.05


class Progress(msgspec.Struct):
    done: int
    total: int


class Beat(msgspec.Struct):
    seq: int
    stamp_ns: int
    pid: int


class Stats(msgspec.Struct):
    received: int
    decode_errors: int
    last: str


class EchoConfig(msgspec.Struct, forbid_unknown_fields=True):
    prefix: str = "echo:"
    beat_hz: float = 20.0
    marker_dir: str = ""
    """If set, write a file here at shutdown, so tests can see shutdown ran."""


class Echo(Actor[EchoConfig]):
    """Serves echo, fail, slow and a count goal; publishes heartbeats on toy/beat."""

    Config = EchoConfig

    async def setup(self) -> None:
        self.ctx.serve("echo", self.echo, Text)
        self.ctx.serve("fail", self.fail, Text)
        self.ctx.serve("slow", self.slow, Count)
        self.ctx.serve_goal("count", self.count, Count)
        self.ctx.serve("stats", self.stats, msgspec.Struct)
        self.inbox = self.ctx.subscribe("toy/in", Text, queue=100)
        self.got = 0
        self.last = ""

    async def stats(self, _req: msgspec.Struct) -> Stats:
        while (msg := self.inbox.poll()) is not None:
            self.got += 1
            self.last = msg.text
        return Stats(received=self.got, decode_errors=self.inbox.decode_errors, last=self.last)

    async def echo(self, req: Text) -> Text:
        return Text(self.config.prefix + req.text)

    async def fail(self, req: Text) -> Text:
        raise ValueError(f"refusing {req.text!r}")

    async def slow(self, req: Count) -> Text:
        await asyncio.sleep(req.delay_s)
        return Text("late")

    async def count(self, req: Count, goal: GoalContext) -> Text:
        for i in range(req.n):
            await asyncio.sleep(req.delay_s)
            goal.progress(Progress(done=i + 1, total=req.n))
        return Text(f"counted {req.n}")

    async def run(self) -> None:
        seq = 0
        while True:
            seq += 1
            self.ctx.publish(
                "toy/beat", Beat(seq=seq, stamp_ns=self.ctx.clock.now_ns(), pid=os.getpid())
            )
            await asyncio.sleep(1.0 / self.config.beat_hz)

    async def shutdown(self) -> None:
        if self.config.marker_dir:
            Path(self.config.marker_dir, f"{self.ctx.name}-{os.getpid()}.down").write_text("ok")


class CallerConfig(msgspec.Struct, forbid_unknown_fields=True):
    peer: str = "echo"
    calls: int = 3
    fail: bool = False


class Caller(Actor[CallerConfig]):
    """A job: calls its peer's echo a few times and reports the result."""

    Config = CallerConfig

    async def run(self) -> JobResult:
        await self.ctx.wait_for_actors([self.config.peer], timeout=20)
        for i in range(self.config.calls):
            reply = await self.ctx.call(self.config.peer, "echo", Text(f"hi{i}"), Text)
            self.ctx.event("progress", f"call {i}: {reply.text}")
        return JobResult(ok=not self.config.fail, summary="caller done")


class Tick(msgspec.Struct):
    stamp_ns: int
    seq: int


class TickerConfig(msgspec.Struct, forbid_unknown_fields=True):
    period_ms: int = 200


class Ticker(Actor[TickerConfig]):
    """A controller stand-in: one command per period on the runtime clock, absolute deadlines."""

    Config = TickerConfig

    async def run(self) -> None:
        period = self.config.period_ms * 1_000_000
        clock = self.ctx.clock
        if isinstance(clock, LockstepClock):
            await clock.wait_started()
        deadline = clock.now_ns()
        seq = 0
        while True:
            await clock.sleep_until_ns(deadline)
            seq += 1
            self.ctx.publish("toy/cmd", Tick(stamp_ns=deadline, seq=seq))
            deadline += period
