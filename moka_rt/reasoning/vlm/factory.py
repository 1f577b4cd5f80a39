"""Build the configured VLM backend: the backend, wrapped in recording and the call budget."""

from __future__ import annotations

from moka_rt.reasoning.oracle import ContextProvider, OracleBackend
from moka_rt.reasoning.vlm.anthropic import AnthropicBackend
from moka_rt.reasoning.vlm.base import VLMBackend
from moka_rt.reasoning.vlm.budget import BudgetedBackend
from moka_rt.reasoning.vlm.config import VLMConfig
from moka_rt.reasoning.vlm.gemini import GeminiBackend
from moka_rt.reasoning.vlm.latency import DelayedBackend
from moka_rt.reasoning.vlm.openai import OpenAIBackend
from moka_rt.reasoning.vlm.record import RecordingBackend
from moka_rt.reasoning.vlm.replay import ReplayBackend


def make_backend(config: VLMConfig, oracle: ContextProvider | None = None) -> BudgetedBackend:
    """The backend ``config`` names; ``oracle`` supplies the oracle's context for requests that
    carry none. Call ``new_episode()`` on the result at the start of each episode."""
    inner: VLMBackend
    if config.backend == "oracle":
        inner = OracleBackend(config, context_provider=oracle)
    elif config.backend == "openai":
        inner = OpenAIBackend(config)
    elif config.backend == "anthropic":
        inner = AnthropicBackend(config)
    elif config.backend == "gemini":
        inner = GeminiBackend(config)
    else:
        inner = ReplayBackend(config.replay)
    if config.added_latency_s:
        inner = DelayedBackend(inner, config.added_latency_s)
    if config.record:
        inner = RecordingBackend(inner, config.record)
    return BudgetedBackend(inner, config.budget_calls)
