"""Helpers for integration tests over real Zenoh on loopback: free ports, a router, a client
context, and processes that are always cleaned up."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import textwrap
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import Clock, RealtimeClock
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.keys import Keys

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def next_tick(ticks, after: int, timeout: float = 30) -> int:
    """The stamp of the next ``clock`` tick later than ``after`` from the subscription ``ticks``
    (a lockstep tick is published again while its barrier waits: each stamp counts once)."""
    while (stamp := (await ticks.next(timeout=timeout)).stamp_ns) <= after:
        pass
    return stamp


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@contextlib.asynccontextmanager
async def router(port: int, lease_ms: int = 1000) -> AsyncIterator[Bus]:
    bus = Bus.open(
        zenoh_config(mode="router", listen=[endpoint(port)], lease_ms=lease_ms),
        asyncio.get_running_loop(),
    )
    try:
        yield bus
    finally:
        bus.close()


@contextlib.asynccontextmanager
async def client_context(
    port: int, namespace: str, name: str = "tester", clock: Clock | None = None
) -> AsyncIterator[ActorContext]:
    bus = Bus.open(
        zenoh_config(mode="client", connect=[endpoint(port)], lease_ms=1000),
        asyncio.get_running_loop(),
    )
    ctx = ActorContext(
        name=name, group="tests", bus=bus, keys=Keys(namespace), clock=clock or RealtimeClock()
    )
    try:
        yield ctx
    finally:
        await ctx.close()
        bus.close()


def write_config(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    return env


@contextlib.contextmanager
def spawn(argv: list[str], **kwargs) -> Iterator[subprocess.Popen[str]]:
    """Start a process in its own session; kill its whole process group on exit."""
    proc = subprocess.Popen(
        argv,
        cwd=REPO,
        env=kwargs.pop("env", None) or child_env(),
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        if proc.stdout:
            proc.stdout.close()


def moka_rt(*args: str) -> list[str]:
    return [sys.executable, "-m", "moka_rt.cli", *args]


def group_process(config: Path, group: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "moka_rt.runtime.group", str(config), "--group", group, *extra]


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
