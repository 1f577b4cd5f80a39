"""What an actor receives: publish, subscribe, serve, call, goals, the clock, a logger, metrics.

Calls go to ``<ns>/rpc/<actor>/<method>``; every actor serves all its methods from one
queryable on ``<ns>/rpc/<actor>/**`` and dispatches by method name, so a call to a method that
does not exist gets a clear remote error listing the methods, and a call to an actor that does
not exist gets :class:`NoSuchActor`.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import os
import socket
import time
from collections.abc import Awaitable, Callable
from typing import Any, NamedTuple, TypeVar

import msgspec
import zenoh

from moka_rt import msgs
from moka_rt.runtime.bus import Bus, Inbox
from moka_rt.runtime.clock import Clock
from moka_rt.runtime.errors import (
    UNDECODABLE,
    BadReply,
    CallTimeout,
    NoSuchActor,
    RemoteError,
)
from moka_rt.runtime.goals import GoalContext, GoalHandle, GoalServer, new_goal_id
from moka_rt.runtime.keys import Keys, check_name
from moka_rt.runtime.subscription import Subscription

T = TypeVar("T")
R = TypeVar("R")
P = TypeVar("P")

RequestHandler = Callable[[Any], Awaitable[Any]]


class ServedMethod(NamedTuple):
    """A method an actor serves on ``<ns>/rpc/<actor>/<method>``."""

    name: str
    key: str
    request_type: type
    """What the request decodes as (for a goal: the payload of its :class:`msgs.GoalRequest`)."""
    goal: bool


LEVELS = {
    "debug": logging.DEBUG,
    "info": logging.INFO,
    "warning": logging.WARNING,
    "error": logging.ERROR,
}


class EventHandler(logging.Handler):
    """Publishes log records of an actor's logger as :class:`msgs.Event` on its events key."""

    def __init__(self, ctx: ActorContext, level: int) -> None:
        super().__init__(level)
        self._ctx = ctx

    def emit(self, record: logging.LogRecord) -> None:
        try:
            message = record.getMessage()
        except (TypeError, ValueError):
            message = str(record.msg)
        data = getattr(record, "data", None) or {}
        kind = getattr(record, "kind", "log")
        self._ctx._publish_event(record.levelname.lower(), kind, message, data)


class ActorContext:
    """The runtime as one actor sees it."""

    def __init__(
        self,
        *,
        name: str,
        group: str,
        bus: Bus,
        keys: Keys,
        clock: Clock,
        log_level: str = "info",
        class_path: str = "",
    ) -> None:
        self.name = check_name("actor", name)
        self.group = group
        self.bus = bus
        self.keys = keys
        self.clock = clock
        self.class_path = class_path
        self.started_ns = time.time_ns()
        self.log = logging.getLogger(f"moka.{name}")
        self.log.setLevel(LEVELS[log_level])
        self._event_handler = EventHandler(self, LEVELS[log_level])
        self.log.addHandler(self._event_handler)
        self._methods: dict[str, tuple[RequestHandler, type, bool]] = {}
        self._queryable: zenoh.Queryable | None = None
        self._goals = GoalServer(self)
        self._subscriptions: list[Subscription[Any]] = []
        self._undeclare: list[Callable[[], None]] = []
        self._tasks: set[asyncio.Task[Any]] = set()
        self._counters: dict[str, float] = {}
        self._gauges: dict[str, float] = {}
        self._bad_keys: set[str] = set()
        self._seqs: dict[str, int] = {}
        self._event_key = keys.events(name)

    # -- publish / subscribe -------------------------------------------------------------------

    def publish(self, key: str, message: Any, *, large: bool = False) -> None:
        """Encode ``message`` and put it on ``key`` (relative keys are under the namespace).
        ``large`` (camera frames): at least one of a burst arrives, see :meth:`Bus.put`."""
        self.bus.put(self.keys.absolute(key), msgs.encode(message), block_first=large)

    def next_seq(self, stream: str) -> int:
        """A per-stream sequence number for the ``seq`` field of stream messages."""
        seq = self._seqs.get(stream, 0) + 1
        self._seqs[stream] = seq
        return seq

    def subscribe(self, key: str, message_type: type[T], *, queue: int = 1) -> Subscription[T]:
        """Subscribe to ``key``: latest-wins when ``queue == 1``, else a bounded queue."""
        key = self.keys.absolute(key)
        inbox = Inbox(self.bus.loop, queue)
        sub: Subscription[T] = Subscription(key, message_type, inbox, self._bad_payload)
        zsub = self.bus.subscribe(key, inbox)
        sub.undeclare = zsub.undeclare
        self._undeclare.append(zsub.undeclare)
        self._subscriptions.append(sub)
        return sub

    @property
    def subscriptions(self) -> tuple[Subscription[Any], ...]:
        """The actor's subscriptions (key, message type, counters), in the order made."""
        return tuple(self._subscriptions)

    def served_methods(self) -> list[ServedMethod]:
        """Every method the actor serves, the runtime's own (``_info``, ``_cancel``, ...) too."""
        return [
            ServedMethod(name, self.keys.rpc(self.name, name), request_type, goal)
            for name, (_handler, request_type, goal) in sorted(self._methods.items())
        ]

    def _bad_payload(self, key: str, exc: Exception) -> None:
        self.count("decode_errors")
        if key not in self._bad_keys:
            self._bad_keys.add(key)
            self.log.warning(
                "dropped a message on %s that does not decode: %s (further ones are only counted)",
                key,
                exc,
            )

    # -- serving -------------------------------------------------------------------------------

    def serve(self, method: str, handler: RequestHandler, request_type: type) -> None:
        """Serve ``<ns>/rpc/<actor>/<method>``: ``handler(request)`` returns the reply Struct."""
        self._register(method, handler, request_type, goal=False)

    def serve_goal(
        self, method: str, handler: Callable[[Any, GoalContext], Awaitable[Any]], request_type: type
    ) -> None:
        """Serve a long action: ``handler(request, goal)`` reports ``goal.progress(...)`` and
        returns the result; it is cancelled by the caller's ``cancel()``."""
        self._register(method, handler, request_type, goal=True)

    def _register(self, method: str, handler: Any, request_type: type, *, goal: bool) -> None:
        check_name("method", method)
        if method in self._methods:
            raise ValueError(f"actor {self.name!r} already serves {method!r}")
        self._methods[method] = (handler, request_type, goal)
        self._ensure_queryable()

    def _ensure_queryable(self) -> None:
        if self._queryable is not None:
            return
        self._methods.setdefault("_info", (self._info, msgs.Empty, False))
        self._methods.setdefault("_cancel", (self._cancel_goal, msgs.GoalCancel, False))
        self._methods.setdefault("_goal_status", (self._goal_status, msgs.GoalCancel, False))
        self._rpc_prefix = self.keys.rpc(self.name, "")
        self._queryable = self.bus.queryable(self.keys.rpc(self.name), self._on_query)
        self._undeclare.append(self._queryable.undeclare)

    async def _info(self, _request: msgs.Empty) -> msgs.ActorInfo:
        return msgs.ActorInfo(
            name=self.name,
            group=self.group,
            host=socket.gethostname(),
            pid=os.getpid(),
            cls=self.class_path,
            started_ns=self.started_ns,
            methods=sorted(m for m in self._methods if not m.startswith("_")),
        )

    async def _cancel_goal(self, request: msgs.GoalCancel) -> msgs.Empty:
        self._goals.cancel(request.goal_id)
        return msgs.Empty()

    async def _goal_status(self, request: msgs.GoalCancel) -> msgs.GoalUpdate:
        return self._goals.status(request.goal_id)

    def _on_query(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        method = key[len(self._rpc_prefix) :] if key.startswith(self._rpc_prefix) else key
        self.spawn(self._answer(query, method, payload))

    async def _answer(self, query: zenoh.Query, method: str, payload: bytes) -> None:
        started = time.perf_counter()
        try:
            entry = self._methods.get(method)
            if entry is None:
                self.count("unknown_methods")
                available = ", ".join(sorted(m for m in self._methods if not m.startswith("_")))
                self._reply_err(
                    query,
                    "NoSuchMethod",
                    f"actor {self.name!r} has no method {method!r}; "
                    f"available: {available or 'none'}",
                )
                return
            handler, request_type, is_goal = entry
            try:
                if is_goal:
                    start = msgs.decode(payload, msgs.GoalRequest)
                    request = msgs.decode(start.payload, request_type)
                else:
                    request = msgs.decode(payload, request_type)
            except UNDECODABLE as exc:
                self.count("bad_requests")
                self._reply_err(
                    query,
                    "BadRequest",
                    f"{method}: request does not decode as {request_type.__name__}: {exc}",
                )
                return
            if is_goal:
                self._goals.start(method, handler, request, start.goal_id)
                query.reply(query.key_expr, msgs.encode(msgs.GoalAccepted(goal_id=start.goal_id)))
                return
            try:
                result = await handler(request)
            except Exception as exc:
                self.count("request_errors")
                self._reply_err(query, type(exc).__name__, str(exc))
                return
            query.reply(query.key_expr, msgs.encode(result if result is not None else msgs.Empty()))
        finally:
            query.drop()
            self.gauge(f"serve_ms.{method}", (time.perf_counter() - started) * 1e3)

    def _reply_err(self, query: zenoh.Query, kind: str, message: str) -> None:
        query.reply_err(msgs.encode(msgs.RpcError(type=kind, message=message)))

    # -- calling -------------------------------------------------------------------------------

    async def call(
        self, actor: str, method: str, request: Any, reply_type: type[R], *, timeout: float = 5.0
    ) -> R:
        """Call ``actor``'s ``method``; raises :class:`CallTimeout`, :class:`NoSuchActor`,
        :class:`RemoteError` or :class:`BadReply`."""
        payload = await self._request(actor, method, msgs.encode(request), timeout)
        try:
            return msgs.decode(payload, reply_type)
        except UNDECODABLE as exc:
            raise BadReply(actor, method, f"reply is not a {reply_type.__name__}: {exc}") from None

    async def _request(self, actor: str, method: str, payload: bytes, timeout: float) -> bytes:
        key = self.keys.rpc(actor, method)
        started = time.monotonic()
        try:
            reply = await self.bus.get(key, payload, timeout)
        except TimeoutError:
            self.count("call_timeouts")
            raise CallTimeout(actor, method, f"no reply within {timeout:.3g} s") from None
        elapsed = time.monotonic() - started
        self._gauges[f"call_ms.{actor}.{method}"] = elapsed * 1e3
        if reply is None:
            if elapsed >= timeout * 0.9:
                raise CallTimeout(actor, method, f"no reply within {timeout:.3g} s")
            raise NoSuchActor(
                actor,
                method,
                f"no actor {actor!r} serves requests under namespace {self.keys.namespace!r}",
            )
        if not reply.ok:
            try:
                err = msgs.decode(reply.payload, msgs.RpcError)
            except UNDECODABLE:
                err = msgs.RpcError(
                    type="ZenohError", message=reply.payload.decode(errors="replace")
                )
            if err.type == "ZenohError" and "timeout" in err.message.lower():
                raise CallTimeout(actor, method, f"no reply within {timeout:.3g} s")
            raise RemoteError(actor, method, err.type, err.message)
        return reply.payload

    async def start_goal(
        self,
        actor: str,
        method: str,
        request: Any,
        *,
        result_type: type[R] | None = None,
        progress_type: type[P] | None = None,
        timeout: float = 5.0,
    ) -> GoalHandle[P, R]:
        """Start ``actor``'s long action ``method``; returns once it is accepted."""
        goal_id = new_goal_id()
        handle: GoalHandle[P, R] = GoalHandle(
            self, actor, method, goal_id, progress_type, result_type
        )
        sub = self.bus.subscribe_keyed(self.keys.goal(actor, goal_id), handle._on_update)
        handle._cleanup.append(sub.undeclare)
        live = self.bus.watch_liveliness(
            self.keys.alive(actor), handle._on_liveliness, history=False
        )
        handle._cleanup.append(live.undeclare)
        start = msgs.GoalRequest(goal_id=goal_id, payload=msgs.encode(request))
        try:
            await self.call(actor, method, start, msgs.GoalAccepted, timeout=timeout)
        except BaseException:
            handle.close()
            raise
        return handle

    # -- events, metrics, helpers --------------------------------------------------------------

    def event(self, kind: str, message: str, *, level: str = "info", **data: Any) -> None:
        """Log ``message`` and publish it as a structured event of ``kind`` with ``data``."""
        self.log.log(LEVELS[level], message, extra={"kind": kind, "data": data})

    def _publish_event(self, level: str, kind: str, message: str, data: dict[str, Any]) -> None:
        event = msgs.Event(
            stamp_ns=self.clock.now_ns(),
            actor=self.name,
            level=level,
            kind=kind,
            message=message,
            data=data,
        )
        try:
            payload = msgs.encode(event)
        except (TypeError, msgspec.EncodeError):
            payload = msgs.encode(
                msgs.Event(
                    stamp_ns=event.stamp_ns,
                    actor=self.name,
                    level=level,
                    kind=kind,
                    message=message,
                )
            )
        self.bus.put(self._event_key, payload)

    def count(self, name: str, n: float = 1) -> None:
        self._counters[name] = self._counters.get(name, 0) + n

    def gauge(self, name: str, value: float) -> None:
        self._gauges[name] = value

    def metrics_snapshot(self) -> dict[str, float]:
        values = dict(self._counters)
        values.update(self._gauges)
        for sub in self._subscriptions:
            tag = sub.key.removeprefix(self.keys.namespace + "/")
            values[f"sub.{tag}.dropped"] = sub.dropped
            values[f"sub.{tag}.depth"] = sub.depth
            values[f"sub.{tag}.decode_errors"] = sub.decode_errors
            values[f"sub.{tag}.received"] = sub.received
            values[f"sub.{tag}.delivered"] = sub.delivered
            values[f"sub.{tag}.superseded"] = sub.superseded
        return values

    def publish_metrics(self) -> None:
        self.bus.put(
            self.keys.metrics(self.name),
            msgs.encode(
                msgs.Metrics(
                    stamp_ns=self.clock.now_ns(), actor=self.name, values=self.metrics_snapshot()
                )
            ),
        )

    def spawn(self, coro: Awaitable[Any], *, name: str | None = None) -> asyncio.Task[Any]:
        """Run ``coro`` as a task owned by the actor (cancelled at shutdown, errors logged)."""
        task = asyncio.ensure_future(coro)
        if name:
            task.set_name(name)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            self.log.error("task %s failed: %r", task.get_name(), task.exception())

    async def run_blocking(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        """Run CPU or blocking work in a worker thread, off the event loop."""
        return await asyncio.to_thread(functools.partial(fn, *args, **kwargs))

    async def wait_for_actors(self, names: list[str], timeout: float) -> None:
        """Wait until every named actor's liveliness token is present."""
        deadline = time.monotonic() + timeout
        missing = list(names)
        while True:
            alive = {self.keys.actor_of_alive(k) for k in await self.bus.alive(self.keys.alive())}
            missing = [n for n in names if n not in alive]
            if not missing:
                return
            if time.monotonic() >= deadline:
                raise TimeoutError(
                    f"{self.name}: actors not running after {timeout:.0f} s: {', '.join(missing)}"
                )
            await asyncio.sleep(0.1)

    async def close(self) -> None:
        """Cancel the actor's tasks and goals and undeclare its keys."""
        await self._goals.cancel_all()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        if tasks:
            await asyncio.gather(*tasks, return_exceptions=True)
        for undeclare in reversed(self._undeclare):
            try:
                undeclare()
            except zenoh.ZError as exc:
                self.log.debug("undeclare at close: %s", exc)
        self._undeclare.clear()
        self.log.removeHandler(self._event_handler)
