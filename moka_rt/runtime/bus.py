"""The Zenoh session of one process, bridged to its asyncio event loop.

Zenoh calls its callbacks on its own threads. Every callback here only copies the payload out and
hands it to the event loop (``loop.call_soon_threadsafe``), never blocking zenoh's threads; all
decoding and handling happen on the loop.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import zenoh

log = logging.getLogger(__name__)


def zenoh_config(
    *,
    mode: str,
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    multicast_scouting: bool = False,
    lease_ms: int = 3000,
    keep_alive: int = 4,
    extra: dict[str, Any] | None = None,
    security: dict[str, Any] | None = None,
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints (never the listen-on-all-interfaces default).

    ``security`` (TLS, user/password, access control, from
    :func:`moka_rt.runtime.security.session_settings`) and then ``extra`` are JSON5 paths ->
    values applied last, ``extra`` winning.
    """
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(True))
    # ``lease_ms`` is the promise: a silent peer is declared gone within it. Zenoh notices an
    # expired lease up to a keep-alive period late, so its own lease is shorter by that much.
    transport_lease = max(1, round(lease_ms * (1.0 - 1.0 / max(keep_alive, 2))))
    conf.insert_json5("transport/link/tx/lease", json.dumps(transport_lease))
    conf.insert_json5("transport/link/tx/keep_alive", json.dumps(keep_alive))
    if mode == "client":
        # Retry the router for a while instead of failing at once (startup in any order).
        conf.insert_json5("connect/timeout_ms", json.dumps(-1))
        conf.insert_json5("connect/exit_on_failure", json.dumps(False))
    for key, value in {**(security or {}), **(extra or {})}.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


class Inbox:
    """A bounded, thread-safe buffer of received payloads with a drop count.

    Zenoh's thread calls :meth:`push`; the event loop awaits :meth:`get`. When full, the oldest
    payload is dropped and counted (``maxlen=1`` is latest-wins). Every payload received is
    eventually taken, counted in :attr:`dropped` (pushed out when full) or in :attr:`skipped`
    (passed over by :meth:`pop_latest`), or still buffered; a lock keeps the counts exact when
    a push and a pop race.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, maxlen: int) -> None:
        if maxlen < 1:
            raise ValueError(f"queue size must be at least 1, got {maxlen}")
        self._loop = loop
        self._buf: collections.deque[bytes] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._event = asyncio.Event()
        self._waiting = False
        self.dropped = 0
        self.skipped = 0
        self.received = 0

    def push(self, payload: bytes) -> None:
        """Called on zenoh's thread."""
        with self._lock:
            if len(self._buf) == self._buf.maxlen:
                self.dropped += 1
            self._buf.append(payload)
            self.received += 1
        if self._waiting:
            self._waiting = False
            self._loop.call_soon_threadsafe(self._event.set)

    def pop_nowait(self) -> bytes | None:
        with self._lock:
            return self._buf.popleft() if self._buf else None

    def pop_latest(self) -> bytes | None:
        """The newest payload, discarding older ones (counted in :attr:`skipped`)."""
        with self._lock:
            if not self._buf:
                return None
            self.skipped += len(self._buf) - 1
            latest = self._buf[-1]
            self._buf.clear()
            return latest

    async def wait(self) -> None:
        """Return once at least one payload is buffered."""
        while not self._buf:
            self._event.clear()
            self._waiting = True
            if self._buf:
                self._waiting = False
                return
            await self._event.wait()

    @property
    def maxlen(self) -> int:
        return self._buf.maxlen or 0

    def __len__(self) -> int:
        return len(self._buf)


@dataclass
class ReplyData:
    ok: bool
    payload: bytes


class Bus:
    """One Zenoh session and the event loop it delivers to."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop) -> None:
        self.session = session
        self.loop = loop
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._lock = threading.Lock()
        self._closed = False

    @classmethod
    def open(cls, config: zenoh.Config, loop: asyncio.AbstractEventLoop) -> Bus:
        return cls(zenoh.open(config), loop)

    # -- pub/sub -------------------------------------------------------------------------------

    def put_once(self, key: str, payload: bytes) -> None:
        """Put on a key used once or rarely (a goal's updates): no publisher is declared."""
        if not self._closed:
            self.session.put(key, payload)

    def put(self, key: str, payload: bytes, *, block_first: bool = False) -> None:
        """Put on a stream key; its publisher is declared on first use and kept.

        A stream's messages are dropped when the link's queue stays full (Zenoh's ``drop``
        congestion control): a small message waits 1 ms, a fragmented one up to 50 ms. For
        large messages (camera frames, megabytes) ``block_first`` waits until one is on its
        way and drops the next ones while it is, so a frame published on a quiet stream
        arrives, and a slow reader still never holds the publisher up for more than one.
        The QoS is the one of the key's first put.
        """
        if self._closed:
            return
        publisher = self._publishers.get(key)
        if publisher is None:
            # Log events may be published from worker threads: declare each publisher once.
            with self._lock:
                publisher = self._publishers.get(key)
                if publisher is None:
                    congestion = (
                        zenoh.CongestionControl.BLOCK_FIRST
                        if block_first
                        else zenoh.CongestionControl.DROP
                    )
                    publisher = self.session.declare_publisher(key, congestion_control=congestion)
                    self._publishers[key] = publisher
        publisher.put(payload)

    def subscribe(self, key: str, inbox: Inbox) -> zenoh.Subscriber:
        def on_sample(sample: zenoh.Sample) -> None:
            inbox.push(sample.payload.to_bytes())

        return self.session.declare_subscriber(key, _direct(on_sample))

    def subscribe_keyed(
        self, key: str, on_sample: Callable[[str, bytes], None]
    ) -> zenoh.Subscriber:
        """Subscribe with a handler called on the event loop with (key, payload)."""
        loop = self.loop

        def callback(sample: zenoh.Sample) -> None:
            loop.call_soon_threadsafe(on_sample, str(sample.key_expr), sample.payload.to_bytes())

        return self.session.declare_subscriber(key, _direct(callback))

    # -- queries -------------------------------------------------------------------------------

    def queryable(
        self, key: str, on_query: Callable[[zenoh.Query, str, bytes], None]
    ) -> zenoh.Queryable:
        """Serve ``key``; ``on_query(query, key, payload)`` runs on the event loop and must reply
        (``reply``/``reply_err``) and then drop the query."""
        loop = self.loop

        def callback(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            loop.call_soon_threadsafe(on_query, query, str(query.key_expr), payload)

        return self.session.declare_queryable(key, _direct(callback))

    async def get(self, key: str, payload: bytes, timeout_s: float) -> ReplyData | None:
        """Send a query and return its first reply, or None when zenoh finalises it with none;
        raise ``TimeoutError`` after ``timeout_s``.

        One hop to the event loop per call: the first reply resolves the future; the end of
        the query only does so when no reply came.
        """
        loop = self.loop
        done: asyncio.Future[ReplyData | None] = loop.create_future()
        answered = False
        timer = loop.call_later(timeout_s, _expire, done)

        def on_reply(reply: zenoh.Reply) -> None:
            nonlocal answered
            if answered:
                return
            answered = True
            if reply.ok is not None:
                item = ReplyData(True, reply.ok.payload.to_bytes())
            else:
                item = ReplyData(False, reply.err.payload.to_bytes())
            loop.call_soon_threadsafe(_resolve, done, item)

        def on_done() -> None:
            if not answered:
                loop.call_soon_threadsafe(_resolve, done, None)

        self.session.get(
            key,
            zenoh.handlers.Callback(on_reply, on_done, indirect=False),
            payload=payload,
            timeout=timeout_s + 1.0,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        try:
            return await done
        finally:
            timer.cancel()

    # -- liveliness ----------------------------------------------------------------------------

    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        return self.session.liveliness().declare_token(key)

    def watch_liveliness(
        self, key: str, on_change: Callable[[str, bool], None], *, history: bool = True
    ) -> zenoh.Subscriber:
        """``on_change(key, alive)`` on the event loop for each token appearing or vanishing."""
        loop = self.loop

        def callback(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            loop.call_soon_threadsafe(on_change, str(sample.key_expr), alive)

        return self.session.liveliness().declare_subscriber(key, _direct(callback), history=history)

    async def alive(self, key: str, timeout_s: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens currently matching ``key``."""
        loop = self.loop
        done: asyncio.Future[list[str]] = loop.create_future()
        keys: list[str] = []

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                loop.call_soon_threadsafe(keys.append, str(reply.ok.key_expr))

        def on_done() -> None:
            loop.call_soon_threadsafe(_resolve, done, keys)

        self.session.liveliness().get(
            key, zenoh.handlers.Callback(on_reply, on_done, indirect=False), timeout=timeout_s
        )
        return await done

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for publisher in self._publishers.values():
            try:
                publisher.undeclare()
            except zenoh.ZError:
                log.debug("publisher already gone at close")
        self._publishers.clear()
        self.session.close()


def _direct(callback: Callable[[Any], None]) -> zenoh.handlers.Callback:
    """Run ``callback`` on zenoh's own thread: it only copies and hands over to the loop, so
    the extra Python thread of zenoh's default (indirect) callbacks is not needed."""
    return zenoh.handlers.Callback(callback, indirect=False)


def _resolve(future: asyncio.Future[Any], value: Any) -> None:
    if not future.done():
        future.set_result(value)


def _expire(future: asyncio.Future[Any]) -> None:
    if not future.done():
        future.set_exception(TimeoutError())
