"""``moka-rt ls`` and ``moka-rt echo``: look at a running runtime from any machine."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import msgspec

from moka_rt import msgs
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import RealtimeClock
from moka_rt.runtime.console import summarise
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.errors import CallError
from moka_rt.runtime.keys import Keys


def _bus(connect: list[str], lease_ms: int = 3000, security: dict[str, Any] | None = None) -> Bus:
    conf = zenoh_config(mode="client", connect=connect, lease_ms=lease_ms, security=security)
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    return Bus.open(conf, asyncio.get_running_loop())


async def list_actors(
    connect: list[str],
    namespace: str,
    timeout: float = 2.0,
    security: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Name, group, host, pid (and more) of every live actor, from liveliness and ``_info``."""
    bus = _bus(connect, security=security)
    keys = Keys(namespace)
    ctx = ActorContext(name="moka-rt-ls", group="", bus=bus, keys=keys, clock=RealtimeClock())
    try:
        names = sorted(keys.actor_of_alive(k) for k in await bus.alive(keys.alive(), timeout))
        rows = []
        for name in names:
            try:
                info = await ctx.call(name, "_info", msgs.Empty(), msgs.ActorInfo, timeout=timeout)
                rows.append(msgspec.to_builtins(info))
            except CallError as exc:
                rows.append({"name": name, "group": "?", "host": "?", "pid": 0, "error": str(exc)})
        return rows
    finally:
        await ctx.close()
        bus.close()


def format_actor_table(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return "no live actors"
    header = ("actor", "group", "host", "pid", "up", "methods")
    now = time.time_ns()
    lines = [header]
    for r in rows:
        up = f"{(now - r.get('started_ns', now)) / 1e9:.0f}s" if r.get("started_ns") else "?"
        lines.append(
            (
                r["name"],
                r["group"],
                r["host"],
                str(r["pid"]),
                up,
                ",".join(r.get("methods", [])) or r.get("error", ""),
            )
        )
    widths = [max(len(row[i]) for row in lines) for i in range(len(header))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in lines
    )


async def echo(
    connect: list[str],
    namespace: str,
    key: str,
    *,
    count: int = 0,
    duration_s: float = 0.0,
    out: Any = None,
    security: dict[str, Any] | None = None,
) -> int:
    """Print each message on ``key`` as one JSON line (bytes shown as their length)."""
    import sys

    out = out or sys.stdout
    bus = _bus(connect, security=security)
    keys = Keys(namespace)
    queue: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue(maxsize=1000)

    def on_sample(k: str, payload: bytes) -> None:
        if not queue.full():
            queue.put_nowait((k, payload))

    sub = bus.subscribe_keyed(keys.absolute(key), on_sample)
    seen = 0
    try:
        async with asyncio.timeout(duration_s or None):
            while count == 0 or seen < count:
                k, payload = await queue.get()
                try:
                    value = summarise(msgspec.msgpack.decode(payload))
                except (msgspec.DecodeError, RecursionError):
                    value = {"undecodable": f"<{len(payload)} bytes>"}
                out.write(json.dumps({"key": k, "msg": value}, default=str) + "\n")
                out.flush()
                seen += 1
    except TimeoutError:
        pass
    finally:
        sub.undeclare()
        bus.close()
    return seen
