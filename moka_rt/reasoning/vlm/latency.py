"""A fixed extra wait before each answer: the oracle (or a replay) made as slow as a real VLM.

A real model thinks for seconds; the oracle answers at once. Runs that should see those seconds
(the controller keeping its loop while reasoning waits, a reasoning process killed or frozen in
the middle of a query) set ``added_latency_s``.
"""

from __future__ import annotations

import asyncio
import dataclasses

from moka_rt.reasoning.vlm.base import VLMBackend, VLMReply, VLMRequest


class DelayedBackend:
    """Waits ``delay_s`` seconds, then passes the request to ``inner``; the reply's latency
    includes the wait."""

    def __init__(self, inner: VLMBackend, delay_s: float) -> None:
        if delay_s < 0:
            raise ValueError(f"delay_s is {delay_s}; expected 0 or more seconds")
        self.inner = inner
        self.delay_s = delay_s

    async def complete(self, request: VLMRequest) -> VLMReply:
        await asyncio.sleep(self.delay_s)
        reply = await self.inner.complete(request)
        return dataclasses.replace(reply, latency_s=reply.latency_s + self.delay_s)

    async def aclose(self) -> None:
        close = getattr(self.inner, "aclose", None)
        if close is not None:
            await close()
