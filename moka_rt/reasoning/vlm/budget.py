"""A per-episode limit on VLM calls, so that a re-ask loop can never run away."""

from __future__ import annotations

from moka_rt.reasoning.vlm.base import VLMBackend, VLMBudgetExceeded, VLMReply, VLMRequest


class BudgetedBackend:
    """Passes at most ``calls_per_episode`` requests (0 = unlimited) to ``inner`` between
    calls of :meth:`new_episode`."""

    def __init__(self, inner: VLMBackend, calls_per_episode: int) -> None:
        self.inner = inner
        self.calls_per_episode = calls_per_episode
        self.used = 0

    def new_episode(self) -> None:
        """Start counting again."""
        self.used = 0

    @property
    def remaining(self) -> int | None:
        """Calls left in this episode (None = unlimited)."""
        return None if not self.calls_per_episode else self.calls_per_episode - self.used

    async def complete(self, request: VLMRequest) -> VLMReply:
        if self.calls_per_episode and self.used >= self.calls_per_episode:
            raise VLMBudgetExceeded(
                f"the VLM call budget of {self.calls_per_episode} calls for this episode is used "
                f"up (budget_calls); refused a {request.purpose} request"
            )
        self.used += 1
        return await self.inner.complete(request)

    async def aclose(self) -> None:
        close = getattr(self.inner, "aclose", None)
        if close is not None:
            await close()
