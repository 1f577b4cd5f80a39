"""Typed subscriptions: latest-wins or a bounded queue with a drop count."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from typing import Generic, TypeVar

from moka_rt import msgs
from moka_rt.runtime.bus import Inbox
from moka_rt.runtime.errors import UNDECODABLE

T = TypeVar("T")


class Subscription(Generic[T]):
    """Messages of one type on one key expression.

    ``queue == 1`` is latest-wins: :meth:`latest` gives the newest message without waiting.
    A larger ``queue`` keeps up to that many undelivered messages in order and counts the ones
    dropped when it overflows (:attr:`dropped`). Payloads that do not decode are dropped, counted
    (:attr:`decode_errors`) and reported once through ``on_bad_payload``. Every payload received
    is accounted for: ``received == delivered + decode_errors + superseded + dropped + depth``.
    """

    def __init__(
        self,
        key: str,
        message_type: type[T],
        inbox: Inbox,
        on_bad_payload: Callable[[str, Exception], None],
    ) -> None:
        self.key = key
        self.message_type = message_type
        self._inbox = inbox
        self._decoder = msgs.decoder_for(message_type)
        self._on_bad = on_bad_payload
        self._last: T | None = None
        self.decode_errors = 0
        self.delivered = 0
        """Payloads decoded and handed to the actor."""
        self.undeclare: Callable[[], None] = lambda: None

    @property
    def dropped(self) -> int:
        """Messages lost because the queue was full."""
        return self._inbox.dropped if self._inbox.maxlen > 1 else 0

    @property
    def superseded(self) -> int:
        """Payloads passed over, never decoded, because a newer one had arrived (latest-wins)."""
        replaced = self._inbox.dropped if self._inbox.maxlen == 1 else 0
        return replaced + self._inbox.skipped

    @property
    def received(self) -> int:
        return self._inbox.received

    @property
    def depth(self) -> int:
        """Messages waiting."""
        return len(self._inbox)

    def _decode(self, payload: bytes) -> T | None:
        try:
            message = self._decoder.decode(payload)
        except UNDECODABLE as exc:
            self.decode_errors += 1
            self._on_bad(self.key, exc)
            return None
        self.delivered += 1
        return message

    def latest(self) -> T | None:
        """The newest message received so far (None before the first), without waiting."""
        payload = self._inbox.pop_latest()
        while payload is not None:
            message = self._decode(payload)
            if message is not None:
                self._last = message
                break
            payload = self._inbox.pop_latest()
        return self._last

    def poll(self) -> T | None:
        """The next undelivered message in order, or None when there is none."""
        while (payload := self._inbox.pop_nowait()) is not None:
            message = self._decode(payload)
            if message is not None:
                self._last = message
                return message
        return None

    async def wait(self) -> None:
        """Return once an undelivered message is buffered (without taking it)."""
        await self._inbox.wait()

    async def next(self, timeout: float | None = None) -> T:
        """The next undelivered message, waiting for it (``TimeoutError`` after ``timeout``)."""
        async with asyncio.timeout(timeout):
            while True:
                message = self.poll()
                if message is not None:
                    return message
                await self._inbox.wait()

    async def __aiter__(self) -> AsyncIterator[T]:
        while True:
            yield await self.next()
