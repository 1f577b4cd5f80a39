"""``moka-rt router CONFIG``: a standalone Zenoh router for a runtime config.

It listens and connects where ``[runtime]`` says, with the TLS, user/password and access rules
of ``[runtime.security]``, prints each connection (the remote locator and Zenoh id) and each
actor that comes and goes, and runs until Ctrl-C or SIGTERM. Groups then join it with
``moka-rt attach CONFIG --group NAME --connect ENDPOINT``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal

import zenoh

from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.config import LoadedConfig, load_config
from moka_rt.runtime.console import Console
from moka_rt.runtime.errors import ConfigError
from moka_rt.runtime.keys import Keys
from moka_rt.runtime.security import (
    ROUTER_NAME,
    SecurityConfig,
    exposure_warnings,
    session_settings,
)


def router_session_config(loaded: LoadedConfig) -> zenoh.Config:
    """The router's Zenoh config: endpoints, lease, security, then ``runtime.zenoh``."""
    rt = loaded.runtime
    return zenoh_config(
        mode="router",
        listen=rt.listen,
        connect=rt.connect,
        multicast_scouting=rt.multicast_scouting,
        lease_ms=rt.lease_ms,
        keep_alive=rt.keep_alive,
        extra=rt.zenoh,
        security=session_settings(
            rt.security,
            role="router",
            name=ROUTER_NAME,
            namespace=rt.namespace,
            groups=loaded.group_actors(),
        ),
    )


async def serve_router(loaded: LoadedConfig, console: Console | None = None) -> int:
    """Run the router until SIGINT/SIGTERM: 0 then, 1 when it cannot open, 2 when a secret
    it needs is missing."""
    rt = loaded.runtime
    console = console or Console(min_level=rt.log_level)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    for warning in exposure_warnings(rt.listen, rt.connect, rt.security):
        console.line(warning, level="warning")
    try:
        conf = router_session_config(loaded)
    except ConfigError as exc:
        console.line(f"{loaded.path}: {exc}", level="error")
        return 2
    try:
        bus = Bus.open(conf, loop)
    except zenoh.ZError as exc:
        console.line(f"cannot open the router on {', '.join(rt.listen)}: {exc}", level="error")
        return 1
    keys = Keys(rt.namespace)

    def on_link(event: zenoh.LinkEvent) -> None:
        opened = event.kind == zenoh.SampleKind.PUT
        line = f"{'+' if opened else '-'} connection {event.link.dst} ({event.link.zid})"
        loop.call_soon_threadsafe(console.line, line)

    def on_actor(key: str, alive: bool) -> None:
        actor = keys.actor_of_alive(key)
        console.line(f"+ actor {actor}" if alive else f"- actor {actor} (gone)")

    links = bus.session.info.declare_link_events_listener(
        zenoh.handlers.Callback(on_link, indirect=False), history=False
    )
    actors = bus.watch_liveliness(keys.alive(), on_actor)
    console.line(
        f"router listening on {', '.join(rt.listen)} (namespace {rt.namespace!r}; "
        f"{describe_security(rt.security)})"
    )
    try:
        await stop.wait()
        console.line("router stopping")
    finally:
        for entity in (actors, links):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        bus.close()
    return 0


def describe_security(security: SecurityConfig) -> str:
    """A short account of what closes the router, e.g. 'TLS (mutual), access rules'."""
    parts = []
    if security.tls is not None:
        parts.append("TLS (mutual)" if security.tls.mutual else "TLS")
    if security.auth is not None:
        parts.append("user/password")
    if security.protected_keys():
        parts.append("access rules for " + ", ".join(security.protected_keys()))
    return ", ".join(parts) or "no security"


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="runtime config (TOML): [runtime] endpoints and security")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set runtime.listen='[\"tls/192.0.2.10:7447\"]'",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    loaded = load_config(args.config, args.overrides, resolve_actors=False)
    return asyncio.run(serve_router(loaded))
