"""Fuzzing a running MOKA-RT: every actor in-process (one Zenoh session per group, as
``moka-rt run`` would have them in processes), the keys they listen on taken from their
contexts, bad payloads put and sent as requests, and the accounting of what was dropped.

Used by ``tests/test_fuzz.py`` and ``tests/benchmarks/bench_fuzz.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import textwrap
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import zenoh

from moka_rt import msgs
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import RealtimeClock
from moka_rt.runtime.config import load_config
from moka_rt.runtime.context import ActorContext, ServedMethod
from moka_rt.runtime.group import GroupHost
from moka_rt.runtime.keys import Keys
from moka_rt.runtime.subscription import Subscription
from tests.fuzz_payloads import bad_goal_payloads, bad_payloads, decodes, deep_payload

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
clock = "realtime"
lease_ms = 2000
log_level = "error"

[groups.world]
actors = ["sim"]

[groups.control]
actors = ["controller"]

[groups.perception]
actors = ["perception", "grasping"]

[groups.reasoning]
actors = ["reasoning"]

[groups.episode]
actors = ["orchestrator"]

[groups.recording]
actors = ["recorder"]

[sim]
task = "drawer_closing"
width = 320
height = 240

[reasoning.vlm]
backend = "oracle"

[orchestrator]
run_on_start = false
output_dir = "{tmp}/runs"

[recorder]
root = "{tmp}/dataset"
"""
UNKNOWN_METHODS = 4
"""Requests per actor to methods it does not serve."""
DEEP_ALONE = 3
"""Deeply nested payloads put on the robot's command when the sim is sure to decode them."""
ACTORS = ("sim", "controller", "perception", "grasping", "reasoning", "orchestrator", "recorder")


@dataclass
class Runtime:
    """The running actors, a client session to fuzz them from, and the router."""

    hosts: dict[str, GroupHost]
    tasks: dict[str, asyncio.Task[int]]
    client: ActorContext

    @property
    def contexts(self) -> dict[str, ActorContext]:
        return {ctx.name: ctx for host in self.hosts.values() for ctx in host.contexts}

    def failures(self) -> list[str]:
        """Groups that stopped or failed (an actor that died stops its group)."""
        out = []
        for name, host in self.hosts.items():
            if host.failed or self.tasks[name].done():
                out.append(f"group {name}: {host.failed or 'stopped'}")
        return out


@contextlib.asynccontextmanager
async def running_runtime(
    tmp: Path, port: int, *, startup_s: float = 120
) -> AsyncIterator[Runtime]:
    ns = f"fz{port}"
    path = tmp / "fuzz.toml"
    path.write_text(textwrap.dedent(CONFIG.format(ns=ns, port=port, tmp=tmp)))
    loaded = load_config(path)
    loop = asyncio.get_running_loop()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = Bus.open(zenoh_config(mode="router", listen=[endpoint], lease_ms=2000), loop)
    client_bus = Bus.open(zenoh_config(mode="client", connect=[endpoint], lease_ms=2000), loop)
    client = ActorContext(
        name="fuzzer", group="tests", bus=client_bus, keys=Keys(ns), clock=RealtimeClock()
    )
    hosts = {name: GroupHost(loaded, name) for name in loaded.groups}
    tasks = {name: asyncio.create_task(host.run()) for name, host in hosts.items()}
    try:
        await client.wait_for_actors(list(ACTORS), timeout=startup_s)
        yield Runtime(hosts, tasks, client)
    finally:
        for host in hosts.values():
            host.request_stop()
        await asyncio.gather(*tasks.values(), return_exceptions=True)
        await client.close()
        client_bus.close()
        router.close()


# -- what to fuzz ---------------------------------------------------------------------------------


@dataclass
class KeyTarget:
    """A subscribed key and every actor subscription on it."""

    key: str
    message_type: type
    subscriptions: list[tuple[str, Subscription[Any]]]


def subscribed_keys(contexts: dict[str, ActorContext]) -> list[KeyTarget]:
    targets: dict[str, KeyTarget] = {}
    for name, ctx in contexts.items():
        for sub in ctx.subscriptions:
            target = targets.setdefault(sub.key, KeyTarget(sub.key, sub.message_type, []))
            target.subscriptions.append((name, sub))
    return list(targets.values())


def served_methods(contexts: dict[str, ActorContext]) -> list[tuple[str, ServedMethod]]:
    return [(name, m) for name, ctx in contexts.items() for m in ctx.served_methods()]


# -- counting -------------------------------------------------------------------------------------


@dataclass
class SubCounts:
    received: int
    delivered: int
    decode_errors: int
    superseded: int
    dropped: int
    depth: int

    @classmethod
    def of(cls, sub: Subscription[Any]) -> SubCounts:
        return cls(
            sub.received, sub.delivered, sub.decode_errors, sub.superseded, sub.dropped, sub.depth
        )

    @property
    def accounted(self) -> int:
        return self.delivered + self.decode_errors + self.superseded + self.dropped + self.depth


async def consistent_counts(sub: Subscription[Any], tries: int = 200) -> SubCounts:
    """Counters read while no push is half-way (messages keep arriving from the sim)."""
    counts = SubCounts.of(sub)
    for _ in range(tries):
        if counts.received == counts.accounted:
            return counts
        await asyncio.sleep(0.002)
        counts = SubCounts.of(sub)
    return counts


@dataclass
class FuzzReport:
    """What one fuzzing run sent and what the runtime counted."""

    keys: list[str] = field(default_factory=list)
    sent: int = 0
    skipped_valid: int = 0
    """Payloads that happened to decode as a valid request: not sent (they would be obeyed)."""
    error_replies: int = 0
    problems: list[str] = field(default_factory=list)


async def fuzz_subscriptions(
    rt: Runtime,
    rng: np.random.Generator,
    n: int,
    report: FuzzReport,
    *,
    huge: int = 1,
    spread_s: float = 2.0,
) -> dict[tuple[str, str], tuple[SubCounts, SubCounts, int]]:
    """Put ``n`` payloads on every subscribed key except the robot's command (see
    :func:`fuzz_robot_command`), all of them, decodable or not, over ``spread_s`` per key.
    Returns per (actor, key) the counts before, after and the number of bad payloads put."""
    targets = [t for t in subscribed_keys(rt.contexts) if t.key != rt.client.keys.robot_command]
    before = {(a, t.key): SubCounts.of(s) for t in targets for a, s in t.subscriptions}
    bad: dict[str, int] = {}
    for target in targets:
        report.keys.append(target.key)
        payloads = list(bad_payloads(target.message_type, rng, n, huge=huge))
        bad[target.key] = sum(not decodes(p.data, target.message_type) for p in payloads)
        await put_all(rt.client.bus, target.key, [p.data for p in payloads], spread_s)
        report.sent += len(payloads)
    return await settle(rt, targets, before, bad, report)


async def put_all(bus: Bus, key: str, payloads: list[bytes], spread_s: float = 0.0) -> None:
    """Put ``payloads`` on ``key`` over about ``spread_s`` (a reader that samples the newest
    message every tick sees some of them)."""
    # Blocking congestion control: zenoh must not drop what the runtime is meant to count.
    publisher = bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    pause = spread_s / max(1, len(payloads))
    try:
        for payload in payloads:
            publisher.put(payload)
            await asyncio.sleep(pause)
    finally:
        publisher.undeclare()


async def settle(
    rt: Runtime,
    targets: list[KeyTarget],
    before: dict[tuple[str, str], SubCounts],
    bad: dict[str, int],
    report: FuzzReport,
    timeout_s: float = 20.0,
) -> dict[tuple[str, str], tuple[SubCounts, SubCounts, int]]:
    """Wait until every subscription received what was put, then check the accounting."""
    deadline = time.monotonic() + timeout_s
    out = {}
    for target in targets:
        for actor, sub in target.subscriptions:
            start = before[(actor, target.key)]
            expect = bad[target.key]
            while sub.received - start.received < expect and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            after = await consistent_counts(sub)
            out[(actor, target.key)] = (start, after, expect)
            counted = (after.decode_errors - start.decode_errors) + (
                after.superseded - start.superseded
            )
            where = f"{actor} on {target.key}"
            if after.received - start.received < expect:
                report.problems.append(
                    f"{where}: received {after.received - start.received} of {expect} bad"
                )
            if after.received != after.accounted:
                report.problems.append(f"{where}: unaccounted payloads: {after}")
            if counted + after.depth < expect:
                report.problems.append(f"{where}: {expect} bad put, {counted} counted dropped")
            if after.decode_errors - start.decode_errors > expect:
                report.problems.append(f"{where}: more decode errors than bad payloads")
    return out


async def fuzz_methods(
    rt: Runtime,
    rng: np.random.Generator,
    n: int,
    report: FuzzReport,
    *,
    concurrency: int = 16,
    huge: int = 1,
    timeout_s: float = 10.0,
) -> dict[str, int]:
    """Send ``n`` bad requests to every served method (the ones that would decode as a valid
    request are skipped) and a few to methods that do not exist; every one must get an error
    reply naming the fault. Returns the bad requests sent per actor."""
    gate = asyncio.Semaphore(concurrency)
    per_actor: dict[str, int] = {}

    async def ask(key: str, payload: bytes, expected: str) -> None:
        async with gate:
            try:
                reply = await rt.client.bus.get(key, payload, timeout_s)
            except TimeoutError:
                report.problems.append(f"{key}: no reply within {timeout_s} s (hang)")
                return
        if reply is None:
            report.problems.append(f"{key}: query ended without a reply")
            return
        if reply.ok:
            report.problems.append(f"{key}: a bad request got an ok reply")
            return
        err = msgs.decode(reply.payload, msgs.RpcError)
        if err.type != expected:
            report.problems.append(f"{key}: error {err.type} ({err.message}), not {expected}")
            return
        report.error_replies += 1

    jobs = []
    for actor, method in served_methods(rt.contexts):
        report.keys.append(method.key)
        make = bad_goal_payloads if method.goal else bad_payloads
        for payload in make(method.request_type, rng, n, huge=huge):
            if decodes(payload.data, method.request_type, goal=method.goal):
                report.skipped_valid += 1
                continue
            per_actor[actor] = per_actor.get(actor, 0) + 1
            jobs.append(ask(method.key, payload.data, "BadRequest"))
    for actor in rt.contexts:
        for i in range(UNKNOWN_METHODS):
            key = rt.client.keys.rpc(actor, f"no_such_method_{i}")
            jobs.append(ask(key, rng.bytes(16), "NoSuchMethod"))
    report.sent += len(jobs)
    await asyncio.gather(*jobs)
    return per_actor


# -- the robot's command ------------------------------------------------------------------------


def invalid_commands(stamp_ns: int) -> list[msgs.RobotCommand]:
    """Commands that decode but must not move the arm: unknown modes, wrong lengths,
    non-finite numbers, a zero quaternion."""
    nan, inf = float("nan"), float("inf")
    down = [0.0, 1.0, 0.0, 0.0]
    here = [0.4, 0.0, 0.5]
    cases: list[dict[str, Any]] = [
        {"mode": "fly", "position": here, "quaternion": down},
        {"mode": "", "joints": [0.0] * 7},
        {"mode": "pose"},
        {"mode": "pose", "position": [0.4, 0.0], "quaternion": down},
        {"mode": "pose", "position": here, "quaternion": [0.0, 1.0, 0.0]},
        {"mode": "pose", "position": here, "quaternion": [0.0, 0.0, 0.0, 0.0]},
        {"mode": "pose", "position": [nan, 0.0, 0.5], "quaternion": down},
        {"mode": "pose", "position": [inf, 0.0, 0.5], "quaternion": down},
        {"mode": "pose", "position": here, "quaternion": [nan, 1.0, 0.0, 0.0]},
        {"mode": "pose", "position": here, "quaternion": down, "gripper": nan},
        {"mode": "pose", "position": here * 40, "quaternion": down},
        {"mode": "twist", "linear": [0.1, 0.0], "angular": [0.0, 0.0, 0.0]},
        {"mode": "twist", "linear": [0.1, 0.0, 0.0], "angular": []},
        {"mode": "twist", "linear": [nan, 0.0, 0.0], "angular": [0.0, 0.0, 0.0]},
        {"mode": "twist", "linear": [0.0, 0.0, 0.0], "angular": [inf, 0.0, 0.0]},
        {"mode": "joints", "joints": [0.0] * 3},
        {"mode": "joints", "joints": [nan] * 7},
        {"mode": "joints", "joints": [0.0] * 7, "gripper": -inf},
    ]
    return [
        msgs.RobotCommand(stamp_ns=stamp_ns, seq=10**9 + i, **case) for i, case in enumerate(cases)
    ]


async def fuzz_robot_command(
    rt: Runtime, rng: np.random.Generator, n: int, report: FuzzReport, *, huge: int = 1
) -> dict[str, Any]:
    """Put ``n`` payloads that do not decode as a RobotCommand, and commands that decode but
    are invalid, on ``robot/command``; measure how far the arm moved meanwhile."""
    keys = rt.client.keys
    target = next(t for t in subscribed_keys(rt.contexts) if t.key == keys.robot_command)
    states = rt.client.subscribe(keys.robot_state, msgs.RobotState)
    await states.next(timeout=10)
    await asyncio.sleep(1.0)
    start = await states.next(timeout=10)
    sim = rt.contexts["sim"]
    bad_commands = sim._counters.get("bad_commands", 0)
    before = {(a, target.key): SubCounts.of(s) for a, s in target.subscriptions}
    payloads = [p.data for p in bad_payloads(msgs.RobotCommand, rng, n, huge=huge)]
    payloads = [p for p in payloads if not decodes(p, msgs.RobotCommand)]
    commands = invalid_commands(0)
    crafted = 0
    # After every ten undecodable payloads one decodable invalid command, freshly stamped.
    for i in range(0, len(payloads), 10):
        await put_all(rt.client.bus, target.key, payloads[i : i + 10], 0.05)
        cmd = msgspec.structs.replace(commands[crafted % len(commands)], stamp_ns=time.time_ns())
        await put_all(rt.client.bus, target.key, [msgs.encode(cmd)], 0.05)
        crafted += 1
    # The deepest payload alone, right after a controller command: the sim decodes it before
    # the next one arrives.
    seen = rt.client.subscribe(target.key, msgs.RobotCommand)
    for _ in range(DEEP_ALONE):
        seen.latest()
        await seen.next(timeout=5)
        await put_all(rt.client.bus, target.key, [deep_payload()])
        await asyncio.sleep(0.1)
    seen.undeclare()
    undecodable = len(payloads) + DEEP_ALONE
    report.keys.append(target.key)
    report.sent += undecodable + crafted
    counts = await settle(rt, [target], before, {target.key: undecodable}, report)
    await asyncio.sleep(0.5)
    end = await states.next(timeout=10)
    states.undeclare()
    rejected = sim._counters.get("bad_commands", 0) - bad_commands
    moved = float(np.linalg.norm(np.subtract(end.ee_position, start.ee_position)))
    joints = float(np.abs(np.subtract(end.joint_positions, start.joint_positions)).max())
    return {
        "counts": counts,
        "crafted": crafted,
        "rejected": rejected,
        "moved_m": moved,
        "joint_change_rad": joints,
        "undecodable": undecodable,
    }
