"""A MOKA runtime to inject faults into, and a session that watches it (for
tests/fault_scenarios.py, tests/test_faults.py and tests/benchmarks/bench_faults.py).

:class:`Runtime` runs ``moka-rt run`` of a shipped task config on its own port and namespace
with a 1 s lease, realtime clock and restarts on failure, and leaves no process behind even
when a test fails: at exit every group process is continued (a frozen one cannot stop), the
launcher is asked to stop, and whatever is left is killed. :class:`Watch` is a client session
that records what a fault is judged by: liveliness changes, events, every ``robot/state`` and
``robot/command``, how the controller's goals ended, and the controller's metrics.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, NamedTuple, TypeVar

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.episode.record import EpisodeRecord
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.goals import GoalHandle
from tests.kernel_harness import REPO, child_env, client_context, free_port, moka_rt, pid_alive

T = TypeVar("T")
ACTORS = ("sim", "perception", "grasping", "reasoning", "controller", "orchestrator")
RESTARTED_GROUPS = ("perception", "reasoning", "control")
"""Groups restarted on failure in these runs (the shipped configs restart none)."""


def runtime_sets(port: int, output_dir: Path, lease_ms: int = 1000) -> list[str]:
    """Overrides for a fault run: own port and namespace, the lease, realtime, restarts."""
    sets = [
        f"runtime.namespace=f{port}",
        f'runtime.listen=["tcp/127.0.0.1:{port}"]',
        f"runtime.lease_ms={lease_ms}",
        'runtime.clock="realtime"',
        "runtime.multicast_scouting=false",
        "runtime.startup_timeout_s=240",
        f'orchestrator.output_dir="{output_dir}"',
        "orchestrator.video_hz=0",
        "orchestrator.report=false",
    ]
    for group in RESTARTED_GROUPS:
        sets += [
            f'groups.{group}.restart="on-failure"',
            f"groups.{group}.backoff_s=0.2",
            f"groups.{group}.max_restarts=10",
        ]
    return sets


class Line(NamedTuple):
    at: float
    """``time.monotonic()`` when the line was read."""
    text: str


class Runtime:
    """``moka-rt run`` of ``configs/sim/<task>.toml`` with fault-run overrides plus ``sets``."""

    def __init__(self, task: str, workdir: Path, *sets: str, lease_ms: int = 1000) -> None:
        self.port = free_port()
        self.namespace = f"f{self.port}"
        self.lease_s = lease_ms / 1000
        self.output_dir = workdir / "runs"
        self.argv = moka_rt("run", str(REPO / "configs" / "sim" / f"{task}.toml"))
        for s in (*runtime_sets(self.port, self.output_dir, lease_ms), *sets):
            self.argv += ["--set", s]
        self.lines: list[Line] = []
        self.process: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._seen_pids: set[int] = set()

    def __enter__(self) -> Runtime:
        self.process = subprocess.Popen(
            self.argv,
            cwd=REPO,
            env=child_env(),
            start_new_session=True,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def _read(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        for text in self.process.stdout:
            self.lines.append(Line(time.monotonic(), text.rstrip("\n")))

    @property
    def output(self) -> str:
        return "\n".join(line.text for line in self.lines)

    def line(self, needle: str, after: float = 0.0) -> Line | None:
        """The first output line containing ``needle`` read at or after ``after``."""
        return next((x for x in list(self.lines) if x.at >= after and needle in x.text), None)

    def group_pids(self) -> list[int]:
        """The launcher's live child processes (the groups)."""
        if self.process is None:
            return []
        pids = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            # The command name may hold spaces; the fields after its closing parenthesis do not.
            fields = stat[stat.rindex(")") + 2 :].split()
            if int(fields[1]) == self.process.pid:
                pids.append(int(entry.name))
        self._seen_pids.update(pids)
        return pids

    def wait_line(self, needle: str, timeout: float) -> Line:
        """Block until an output line contains ``needle``."""
        deadline = time.monotonic() + timeout
        while (found := self.line(needle)) is None:
            if time.monotonic() > deadline or (self.process and self.process.poll() is not None):
                raise AssertionError(f"moka-rt run never printed {needle!r}:\n{self.output}")
            time.sleep(0.05)
        return found

    def wait(self, timeout: float) -> int:
        """Wait for ``moka-rt run`` to exit by itself; its exit code."""
        assert self.process is not None
        code = self.process.wait(timeout=timeout)
        if self._reader is not None:
            self._reader.join(timeout=5)
        return code

    def stop(self, grace_s: float = 15.0) -> None:
        """Stop the launcher and every group process, killing what does not stop."""
        if self.process is None:
            return
        pids = set(self.group_pids()) | self._seen_pids
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
        for pid in pids:
            if pid_alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        if self._reader is not None:
            self._reader.join(timeout=5)
        if self.process.stdout is not None:
            self.process.stdout.close()


class Seen(NamedTuple, Generic[T]):
    at: float
    """``time.monotonic()`` when it arrived."""
    msg: T


@dataclass(frozen=True)
class TickStats:
    """The controller's ticks during a fault: its own lateness figures since ``reset_stats``
    and the rate of the commands it published."""

    p50_ms: float
    p99_ms: float
    max_ms: float
    missed: int
    rate_hz: float
    """Commands per second received in the window."""
    longest_gap_s: float
    """Longest time between two consecutive commands' stamps in the window."""


class Watch:
    """A client session on a :class:`Runtime` recording what faults are judged by."""

    def __init__(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.events: list[Seen[msgs.Event]] = []
        self.states: list[Seen[msgs.RobotState]] = []
        self.commands: list[Seen[msgs.RobotCommand]] = []
        self.metrics: list[Seen[msgs.Metrics]] = []
        self.liveliness: list[tuple[float, str, bool]] = []
        self.motions: list[Seen[tuple[str, str]]] = []
        """How the controller's goals ended: (status, reason), the motion's own status when
        the goal succeeded."""
        self.ctx: ActorContext

    @contextlib.asynccontextmanager
    async def open(self) -> AsyncIterator[Watch]:
        async with client_context(self.runtime.port, self.runtime.namespace, "faults") as ctx:
            self.ctx = ctx
            keys, bus = ctx.keys, ctx.bus
            subs = [
                bus.subscribe_keyed(keys.events(), self._keep(self.events, msgs.Event)),
                bus.subscribe_keyed(
                    keys.absolute("robot/state"), self._keep(self.states, msgs.RobotState)
                ),
                bus.subscribe_keyed(
                    keys.absolute("robot/command"), self._keep(self.commands, msgs.RobotCommand)
                ),
                bus.subscribe_keyed(
                    keys.metrics("controller"), self._keep(self.metrics, msgs.Metrics)
                ),
                bus.subscribe_keyed(keys.goal("controller", "*"), self._on_motion_update),
                bus.watch_liveliness(keys.alive(), self._on_liveliness, history=False),
            ]
            try:
                yield self
            finally:
                for sub in subs:
                    sub.undeclare()

    @staticmethod
    def _keep(into: list[Seen[Any]], kind: type) -> Callable[[str, bytes], None]:
        def on_sample(_key: str, payload: bytes) -> None:
            with contextlib.suppress(msgspec.DecodeError, msgspec.ValidationError):
                into.append(Seen(time.monotonic(), msgs.decode(payload, kind)))

        return on_sample

    def _on_motion_update(self, _key: str, payload: bytes) -> None:
        with contextlib.suppress(msgspec.DecodeError, msgspec.ValidationError):
            update = msgs.decode(payload, msgs.GoalUpdate)
            if update.status == "progress":
                return
            end = (update.status, update.message)
            if update.status == "succeeded" and update.payload:
                result = msgs.decode(update.payload, msgs.MotionResult)
                end = (result.status, result.reason)
            self.motions.append(Seen(time.monotonic(), end))

    def _on_liveliness(self, key: str, alive: bool) -> None:
        self.liveliness.append((time.monotonic(), self.ctx.keys.actor_of_alive(key), alive))

    # -- waiting -------------------------------------------------------------------------------

    async def until(self, probe: Callable[[], T | None], timeout: float, what: str) -> T:
        """Poll ``probe`` until it gives something; ``AssertionError`` naming ``what``."""
        deadline = time.monotonic() + timeout
        while True:
            found = probe()
            if found is not None:
                return found
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"{what}: not seen within {timeout:.0f} s\n--- moka-rt run:\n"
                    + self.runtime.output[-3000:]
                )
            await asyncio.sleep(0.01)

    async def event(
        self, needle: str, *, actor: str = "orchestrator", after: float = 0.0, timeout: float
    ) -> Seen[msgs.Event]:
        def probe() -> Seen[msgs.Event] | None:
            return next(
                (
                    e
                    for e in list(self.events)
                    if e.at >= after and e.msg.actor == actor and needle in e.msg.message
                ),
                None,
            )

        return await self.until(probe, timeout, f"event of {actor} with {needle!r}")

    async def liveliness_change(
        self, actor: str, alive: bool, *, after: float, timeout: float
    ) -> float:
        """When ``actor``'s token appeared (``alive``) or vanished, at or after ``after``."""

        def probe() -> float | None:
            return next(
                (
                    t
                    for t, a, up in list(self.liveliness)
                    if t >= after and a == actor and up == alive
                ),
                None,
            )

        change = "back" if alive else "gone"
        return await self.until(probe, timeout, f"{actor} {change}")

    async def ready(self, timeout: float = 240.0) -> None:
        await self.ctx.wait_for_actors(list(ACTORS), timeout=timeout)

    async def pid(self, actor: str) -> int:
        info = await self.ctx.call(actor, "_info", msgs.Empty(), msgs.ActorInfo, timeout=10.0)
        self.runtime._seen_pids.add(info.pid)
        return info.pid

    # -- the robot and the controller ----------------------------------------------------------

    def states_between(self, start: float, end: float) -> list[msgs.RobotState]:
        return [s.msg for s in list(self.states) if start <= s.at <= end]

    @staticmethod
    def max_speed(states: list[msgs.RobotState]) -> float:
        """The fastest joint speed (rad/s) in ``states`` (0 for none)."""
        return max((max(map(abs, s.joint_velocities)) for s in states), default=0.0)

    async def reset_tick_stats(self) -> tuple[float, int]:
        """Restart the controller's lateness figures; (monotonic, wall ns) of the reset."""
        await self.ctx.call("controller", "reset_stats", msgs.Empty(), msgs.Empty, timeout=5.0)
        return time.monotonic(), time.time_ns()

    async def tick_stats(self, since: tuple[float, int], end: float) -> TickStats | None:
        """The controller's figures for [reset ``since``, ``end``] (at least 2 s): its newest
        metrics at least 1.2 s (6 ticks: its gauges are refreshed every 5) after the reset and
        not after ``end`` + 1.2 s, and the commands received in the window."""
        start, start_ns = since
        end = max(end, start + 2.0)
        await asyncio.sleep(max(0.0, end - time.monotonic()))

        def fresh() -> Seen[msgs.Metrics] | None:
            found = [
                m
                for m in list(self.metrics)
                if m.msg.stamp_ns >= start_ns + 1_200_000_000 and m.at <= end + 1.2
            ]
            return found[-1] if found else None

        try:
            metrics = await self.until(fresh, 2.5, "metrics")
        except AssertionError:
            return None
        values = metrics.msg.values
        stamps = [c.msg.stamp_ns for c in list(self.commands) if start <= c.at <= end]
        window = max(end - start, 1e-9)
        gaps = np.diff(stamps) / 1e9 if len(stamps) > 1 else np.array([window])
        return TickStats(
            p50_ms=values.get("tick_lateness_ms.p50", float("nan")),
            p99_ms=values.get("tick_lateness_ms.p99", float("nan")),
            max_ms=values.get("tick_lateness_ms.max", float("nan")),
            missed=int(values.get("missed_ticks", -1)),
            rate_hz=len(stamps) / window,
            longest_gap_s=float(gaps.max()),
        )

    # -- episodes ------------------------------------------------------------------------------

    async def start_episode(
        self, task: str = "drawer_closing", seed: int = 0
    ) -> GoalHandle[Any, msgs.EpisodeResult]:
        return await self.ctx.start_goal(
            "orchestrator",
            "episode",
            msgs.EpisodeRequest(task=task, seed=seed),
            result_type=msgs.EpisodeResult,
            timeout=15.0,
        )

    @staticmethod
    async def finish_episode(
        handle: GoalHandle[Any, msgs.EpisodeResult], timeout: float
    ) -> EpisodeRecord:
        result = await handle.result(timeout=timeout)
        assert result is not None
        return msgspec.json.decode(result.record_json, type=EpisodeRecord)


@contextlib.contextmanager
def frozen(pid: int) -> Iterator[float]:
    """SIGSTOP ``pid`` (yields the monotonic time of the stop); always SIGCONT it after."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield time.monotonic()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
