"""Typed subscriptions: latest-wins or a bounded queue with a drop count."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from typing import Generic, TypeVar

import msgspec

from moka_rt import msgs
from moka_rt.runtime.bus import Inbox

T = TypeVar("T")


class Subscription(Generic[T]):
    """Messages of one type on one key expression.

    ``queue == 1`` is latest-wins: :meth:`latest` gives the newest message without waiting.
    A larger ``queue`` keeps up to that many undelivered messages in order and counts the ones
    dropped when it overflows (:attr:`dropped`). Payloads that do not decode are dropped, counted
    (:attr:`decode_errors`) and reported once through ``on_bad_payload``.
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
        self.undeclare: Callable[[], None] = lambda: None

    @property
    def dropped(self) -> int:
        """Messages lost because the queue was full."""
        return self._inbox.dropped if self._inbox.maxlen > 1 else 0

    @property
    def received(self) -> int:
        return self._inbox.received

    @property
    def depth(self) -> int:
        """Messages waiting."""
        return len(self._inbox)

    def _decode(self, payload: bytes) -> T | None:
        try:
            return self._decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            self.decode_errors += 1
            self._on_bad(self.key, exc)
            return None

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
