"""Long actions: a goal is started by a call, reports progress and its end on
``<ns>/goal/<actor>/<goal_id>``, and can be cancelled; never a request that blocks for a minute.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from moka_rt import msgs
from moka_rt.runtime.errors import UNDECODABLE, CallError, GoalError

if TYPE_CHECKING:
    from moka_rt.runtime.context import ActorContext

P = TypeVar("P")
R = TypeVar("R")
log = logging.getLogger(__name__)

TERMINAL = ("succeeded", "failed", "cancelled", "lost")
STATUS_POLL_S = 1.0
"""Seconds between a waiting caller's status requests (see :meth:`GoalHandle.result`)."""


def new_goal_id() -> str:
    return uuid.uuid4().hex


class GoalContext:
    """What a goal handler receives: report progress with :meth:`progress`."""

    def __init__(self, ctx: ActorContext, goal_id: str) -> None:
        self._ctx = ctx
        self.goal_id = goal_id
        self._seq = 0
        self._key = ctx.keys.goal(ctx.name, goal_id)

    def _send(self, status: str, payload: bytes = b"", message: str = "") -> msgs.GoalUpdate:
        self._seq += 1
        update = msgs.GoalUpdate(
            goal_id=self.goal_id, seq=self._seq, status=status, payload=payload, message=message
        )
        self._ctx.bus.put_once(self._key, msgs.encode(update))
        return update

    def progress(self, message: Any) -> None:
        """Publish a progress message (any wire Struct of the method's progress type)."""
        self._send("progress", msgs.encode(message))


GoalHandler = Callable[[Any, GoalContext], Awaitable[Any]]


class GoalServer:
    """Runs the goals of one actor: start, cancel, status of recently finished goals."""

    def __init__(self, ctx: ActorContext, keep_finished: int = 64) -> None:
        self._ctx = ctx
        self._running: dict[str, asyncio.Task[Any]] = {}
        self._finished: collections.OrderedDict[str, msgs.GoalUpdate] = collections.OrderedDict()
        self._keep = keep_finished

    def start(self, method: str, handler: GoalHandler, request: Any, goal_id: str) -> None:
        goal = GoalContext(self._ctx, goal_id)
        task = asyncio.create_task(self._run(method, handler, request, goal), name=f"goal-{method}")
        self._running[goal_id] = task

    async def _run(
        self, method: str, handler: GoalHandler, request: Any, goal: GoalContext
    ) -> None:
        try:
            result = await handler(request, goal)
            final = goal._send("succeeded", msgs.encode(result) if result is not None else b"")
        except asyncio.CancelledError:
            final = goal._send("cancelled", message="cancelled")
        except Exception as exc:
            self._ctx.log.warning("goal %s %s failed: %s", method, goal.goal_id, exc)
            final = goal._send("failed", message=f"{type(exc).__name__}: {exc}")
        finally:
            self._running.pop(goal.goal_id, None)
        self._finished[goal.goal_id] = final
        while len(self._finished) > self._keep:
            self._finished.popitem(last=False)

    def cancel(self, goal_id: str) -> bool:
        task = self._running.get(goal_id)
        if task is None:
            return False
        task.cancel()
        return True

    def status(self, goal_id: str) -> msgs.GoalUpdate:
        if goal_id in self._running:
            return msgs.GoalUpdate(goal_id=goal_id, seq=0, status="running")
        if goal_id in self._finished:
            return self._finished[goal_id]
        return msgs.GoalUpdate(goal_id=goal_id, seq=0, status="unknown")

    async def cancel_all(self) -> None:
        tasks = list(self._running.values())
        for task in tasks:
            task.cancel()
        if tasks:
            await asyncio.gather(*tasks, return_exceptions=True)


class GoalHandle(Generic[P, R]):
    """The caller's side of a running goal."""

    def __init__(
        self,
        ctx: ActorContext,
        actor: str,
        method: str,
        goal_id: str,
        progress_type: type[P] | None,
        result_type: type[R] | None,
    ) -> None:
        self._ctx = ctx
        self.actor = actor
        self.method = method
        self.goal_id = goal_id
        self._progress_type = progress_type
        self._result_type = result_type
        self._progress: asyncio.Queue[P] = asyncio.Queue(maxsize=256)
        self._final: asyncio.Future[msgs.GoalUpdate] = asyncio.get_running_loop().create_future()
        self._cleanup: list[Callable[[], None]] = []
        self.latest_progress: P | None = None

    @property
    def done(self) -> bool:
        return self._final.done()

    def _on_update(self, _key: str, payload: bytes) -> None:
        try:
            update = msgs.decode(payload, msgs.GoalUpdate)
        except UNDECODABLE:
            self._ctx.count("decode_errors")
            return
        if update.status == "progress":
            if self._progress_type is None:
                return
            try:
                message = msgs.decode(update.payload, self._progress_type)
            except UNDECODABLE:
                self._ctx.count("decode_errors")
                return
            self.latest_progress = message
            if self._progress.full():
                self._progress.get_nowait()
            self._progress.put_nowait(message)
        elif update.status in TERMINAL:
            self._finish(update)

    def _on_liveliness(self, _key: str, alive: bool) -> None:
        if not alive:
            self._finish(
                msgs.GoalUpdate(
                    goal_id=self.goal_id,
                    seq=0,
                    status="lost",
                    message=f"actor {self.actor!r} went away while the goal ran",
                )
            )

    def _finish(self, update: msgs.GoalUpdate) -> None:
        if not self._final.done():
            self._final.set_result(update)
        self.close()

    def close(self) -> None:
        for undeclare in self._cleanup:
            try:
                undeclare()
            except Exception as exc:  # zenoh raises its own errors on double undeclare
                log.debug("goal cleanup: %s", exc)
        self._cleanup.clear()

    async def progress(self) -> AsyncIterator[P]:
        """Progress messages until the goal ends."""
        while not self._final.done() or not self._progress.empty():
            getter = asyncio.ensure_future(self._progress.get())
            await asyncio.wait({getter, self._final}, return_when=asyncio.FIRST_COMPLETED)
            if getter.done():
                yield getter.result()
            else:
                getter.cancel()
                while not self._progress.empty():
                    yield self._progress.get_nowait()
                return

    async def result(self, timeout: float | None = None) -> R | None:
        """Wait for the end; the result on success, else :class:`GoalError`.

        While waiting it asks the actor for the goal's status every :data:`STATUS_POLL_S`: an
        end whose update was lost (a link cut at that moment) is still seen, and a goal the
        actor no longer knows (it restarted), or an actor that is gone, ends it as ``lost``.
        """
        loop = asyncio.get_running_loop()
        deadline = None if timeout is None else loop.time() + timeout
        while not self._final.done():
            wait = STATUS_POLL_S if deadline is None else min(STATUS_POLL_S, deadline - loop.time())
            if wait <= 0:
                raise GoalError(
                    self.actor, self.method, "timeout", f"no result within {timeout:.1f} s"
                )
            try:
                await asyncio.wait_for(asyncio.shield(self._final), wait)
            except TimeoutError:
                await self._poll_status()
        update = self._final.result()
        if update.status != "succeeded":
            raise GoalError(self.actor, self.method, update.status, update.message)
        if self._result_type is None or not update.payload:
            return None
        return msgs.decode(update.payload, self._result_type)

    async def _poll_status(self) -> None:
        from moka_rt.runtime.errors import CallTimeout, NoSuchActor

        try:
            status = await self._ctx.call(
                self.actor,
                "_goal_status",
                msgs.GoalCancel(goal_id=self.goal_id),
                msgs.GoalUpdate,
                timeout=STATUS_POLL_S,
            )
        except CallTimeout:
            return  # busy or a slow link: keep waiting
        except NoSuchActor:
            status = msgs.GoalUpdate(
                goal_id=self.goal_id,
                seq=0,
                status="lost",
                message=f"actor {self.actor!r} went away while the goal ran",
            )
        except CallError as exc:
            log.debug("goal status of %s/%s: %s", self.actor, self.method, exc)
            return
        if status.status == "unknown":
            status = msgs.GoalUpdate(
                goal_id=self.goal_id,
                seq=0,
                status="lost",
                message=f"actor {self.actor!r} no longer knows the goal (it restarted)",
            )
        if status.status in TERMINAL:
            self._finish(status)

    async def cancel(self, timeout: float = 5.0) -> None:
        """Ask the actor to cancel and wait until the goal has ended."""
        if self._final.done():
            return
        await self._ctx.call(
            self.actor,
            "_cancel",
            msgs.GoalCancel(goal_id=self.goal_id),
            msgs.Empty,
            timeout=timeout,
        )
        try:
            await asyncio.wait_for(asyncio.shield(self._final), timeout)
        except TimeoutError:
            raise GoalError(
                self.actor,
                self.method,
                "cancel-timeout",
                f"goal did not end within {timeout:.1f} s of cancel",
            ) from None
