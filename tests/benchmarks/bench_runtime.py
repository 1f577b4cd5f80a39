"""Benchmark: the actor layer against raw zenoh-python, between two processes on one machine.

Three processes: a Zenoh router, a server, and this client. In the same run it measures
- the call round trip of ``ActorContext.call`` against zenoh's own ``get``/queryable,
- the publish-to-receive latency of ``ActorContext.publish``/``subscribe`` against raw pub/sub,
and prints p50/p99 and the ratios (targets: calls <= 1.5x, pub/sub <= 1.3x raw).

    python tests/benchmarks/bench_runtime.py [--n 2000]
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import RealtimeClock
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.keys import Keys

NS = "bench"


class Ping(msgspec.Struct):
    sent_ns: int
    body: bytes


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client_conf(port: int) -> zenoh.Config:
    return zenoh_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"])


# -- server side ---------------------------------------------------------------------------------


def serve_raw(port: int, rate_hz: float, count: int) -> None:
    session = zenoh.open(client_conf(port))

    def on_query(query: zenoh.Query) -> None:
        query.reply(query.key_expr, query.payload.to_bytes())

    queryable = session.declare_queryable(f"{NS}/raw/rpc", on_query)
    publisher = session.declare_publisher(f"{NS}/raw/stream")
    go = threading.Event()
    session.declare_subscriber(f"{NS}/raw/go", lambda _s: go.set())
    go.wait(60)
    for _ in range(count):
        publisher.put(struct.pack("<q", time.monotonic_ns()) + bytes(56))
        time.sleep(1 / rate_hz)
    time.sleep(1.0)
    del queryable
    session.close()


async def serve_actor(port: int, rate_hz: float, count: int) -> None:
    loop = asyncio.get_running_loop()
    bus = Bus.open(client_conf(port), loop)
    ctx = ActorContext(name="server", group="bench", bus=bus, keys=Keys(NS), clock=RealtimeClock())

    async def echo(req: Ping) -> Ping:
        return req

    ctx.serve("echo", echo, Ping)
    token = bus.declare_token(ctx.keys.alive("server"))
    go = ctx.subscribe("actor/go", Ping)
    await go.next(timeout=60)
    for _ in range(count):
        ctx.publish("actor/stream", Ping(sent_ns=time.monotonic_ns(), body=bytes(40)))
        await asyncio.sleep(1 / rate_hz)
    await asyncio.sleep(1.0)
    token.undeclare()
    await ctx.close()
    bus.close()


# -- client side ---------------------------------------------------------------------------------


def raw_calls(session: zenoh.Session, n: int) -> np.ndarray:
    payload = bytes(64)
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        replies = list(session.get(f"{NS}/raw/rpc", payload=payload, timeout=5))
        out[i] = time.perf_counter_ns() - t0
        assert replies and replies[0].ok is not None
    return out


def raw_stream(session: zenoh.Session, count: int) -> np.ndarray:
    lat: list[int] = []
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        (sent,) = struct.unpack_from("<q", sample.payload.to_bytes())
        lat.append(time.monotonic_ns() - sent)
        if len(lat) >= count:
            done.set()

    sub = session.declare_subscriber(f"{NS}/raw/stream", on_sample)
    time.sleep(0.3)
    session.put(f"{NS}/raw/go", b"1")
    done.wait(120)
    sub.undeclare()
    return np.array(lat, dtype=float)


async def actor_calls(ctx: ActorContext, n: int) -> np.ndarray:
    out = np.empty(n)
    req = Ping(sent_ns=0, body=bytes(48))
    for i in range(n):
        t0 = time.perf_counter_ns()
        await ctx.call("server", "echo", req, Ping)
        out[i] = time.perf_counter_ns() - t0
    return out


async def actor_stream(ctx: ActorContext, count: int) -> np.ndarray:
    sub = ctx.subscribe("actor/stream", Ping, queue=count)
    await asyncio.sleep(0.3)
    ctx.publish("actor/go", Ping(sent_ns=0, body=b""))
    lat = []
    while len(lat) < count:
        msg = await sub.next(timeout=60)
        lat.append(time.monotonic_ns() - msg.sent_ns)
    return np.array(lat, dtype=float)


def stats(samples_ns: np.ndarray) -> tuple[float, float]:
    return float(np.percentile(samples_ns, 50) / 1e3), float(np.percentile(samples_ns, 99) / 1e3)


async def client(port: int, n: int, count: int) -> None:
    session = zenoh.open(client_conf(port))
    bus = Bus.open(client_conf(port), asyncio.get_running_loop())
    ctx = ActorContext(name="client", group="bench", bus=bus, keys=Keys(NS), clock=RealtimeClock())
    await ctx.wait_for_actors(["server"], timeout=10)
    # Alternate raw and actor calls one by one, so that machine noise hits both alike.
    raw_calls(session, 50)  # warm-up
    await actor_calls(ctx, 50)
    raw_parts, act_parts = [], []
    for _ in range(n):
        raw_parts.append(raw_calls(session, 1))
        act_parts.append(await actor_calls(ctx, 1))
    raw_call, act_call = np.concatenate(raw_parts), np.concatenate(act_parts)
    raw_lat = raw_stream(session, count)
    act_lat = await actor_stream(ctx, count)
    await ctx.close()
    bus.close()
    session.close()
    rows = [
        ("call round trip", raw_call, act_call, 1.5),
        ("publish -> receive", raw_lat, act_lat, 1.3),
    ]
    print(
        f"{'':22s}{'raw p50':>10s}{'raw p99':>10s}{'actor p50':>11s}{'actor p99':>11s}"
        f"{'ratio p50':>11s}{'target':>8s}"
    )
    for name, raw, act, target in rows:
        r50, r99 = stats(raw)
        a50, a99 = stats(act)
        print(
            f"{name:22s}{r50:9.0f}us{r99:9.0f}us{a50:10.0f}us{a99:10.0f}us"
            f"{a50 / r50:10.2f}x{target:7.1f}x"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=2000, help="calls per variant")
    parser.add_argument("--stream", type=int, default=1000, help="messages per variant")
    parser.add_argument("--rate", type=float, default=200.0, help="stream rate (Hz)")
    parser.add_argument("--serve", choices=["raw", "actor", "router"])
    parser.add_argument("--port", type=int)
    args = parser.parse_args()
    if args.serve == "router":
        session = zenoh.open(zenoh_config(mode="router", listen=[f"tcp/127.0.0.1:{args.port}"]))
        time.sleep(3600)
        session.close()
        return
    if args.serve == "raw":
        serve_raw(args.port, args.rate, args.stream)
        return
    if args.serve == "actor":
        asyncio.run(serve_actor(args.port, args.rate, args.stream))
        return
    port = free_port()
    me = [
        sys.executable,
        __file__,
        "--port",
        str(port),
        "--rate",
        str(args.rate),
        "--stream",
        str(args.stream),
    ]
    procs = [subprocess.Popen([*me, "--serve", "router"])]
    time.sleep(0.5)
    procs += [
        subprocess.Popen([*me, "--serve", "raw"]),
        subprocess.Popen([*me, "--serve", "actor"]),
    ]
    try:
        time.sleep(1.0)
        print(
            f"two processes via a router on 127.0.0.1, {args.n} calls and {args.stream} "
            f"messages per variant, 64-byte payloads"
        )
        asyncio.run(client(port, args.n, args.stream))
    finally:
        for p in procs:
            p.kill()
            p.wait()


if __name__ == "__main__":
    main()
