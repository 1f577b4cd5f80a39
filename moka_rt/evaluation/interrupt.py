"""Run a long command's coroutine so that Ctrl-C or SIGTERM stops it cleanly.

The worker runtimes of ``eval`` and ``collect`` run in sessions of their own (so a terminal's
Ctrl-C does not reach them half-way); on SIGINT or SIGTERM the coroutine is cancelled instead,
which stops every worker in its ``finally`` and keeps what was written so far.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


class Interrupted(Exception):
    """SIGINT or SIGTERM stopped the command; ``signal_name`` is the one that did."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(f"stopped by {signal_name}")
        self.signal_name = signal_name


def run_interruptible(coro: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(coro)``; SIGINT/SIGTERM cancel it and raise :class:`Interrupted` once
    its cleanup has run."""

    async def main() -> T:
        loop = asyncio.get_running_loop()
        task = asyncio.ensure_future(coro)
        received: list[str] = []

        def stop(sig: signal.Signals) -> None:
            received.append(sig.name)
            task.cancel()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop, sig)
        try:
            return await task
        except asyncio.CancelledError:
            if received:
                raise Interrupted(received[0]) from None
            raise
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    return asyncio.run(main())
