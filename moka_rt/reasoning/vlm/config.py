"""The VLM section of a runtime config, decoded from TOML by msgspec.

Empty strings mean "the backend's default" for ``model``, ``base_url`` and (when left out)
``api_key_env``; ``api_key_env = ""`` means "send no key" (a local OpenAI-compatible server).
"""

from __future__ import annotations

from typing import Literal

import msgspec

Backend = Literal["oracle", "openai", "anthropic", "gemini", "replay"]

DEFAULT_MODEL = {
    "openai": "gpt-4o",
    "anthropic": "claude-3-5-sonnet-latest",
    "gemini": "gemini-1.5-pro",
    "oracle": "oracle",
    "replay": "replay",
}
DEFAULT_BASE_URL = {
    "openai": "https://api.openai.com/v1",
    "anthropic": "https://api.anthropic.com",
    "gemini": "https://generativelanguage.googleapis.com",
}
DEFAULT_KEY_ENV = {
    "openai": "OPENAI_API_KEY",
    "anthropic": "ANTHROPIC_API_KEY",
    "gemini": "GEMINI_API_KEY",
}


class VLMConfig(msgspec.Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """How to reach the VLM, how hard to try, and what to record."""

    backend: Backend = "oracle"
    model: str = ""
    base_url: str = ""
    api_key_env: str | None = None
    """Name of the environment variable that holds the key (the key itself never appears in a
    config); ``None`` = the backend's usual variable, ``""`` = no key."""
    temperature: float = 0.0
    max_tokens: int = 1024
    timeout_s: float = 60.0
    max_retries: int = 3
    backoff_base_s: float = 1.0
    backoff_max_s: float = 30.0
    max_retry_after_s: float = 120.0
    max_concurrency: int = 2
    record: str = ""
    """"" or a JSON-lines file every exchange is appended to."""
    replay: str = ""
    """"" or a recorded file to answer from (with ``backend = "replay"``)."""
    budget_calls: int = 40
    """Calls allowed per episode; 0 = unlimited."""
    added_latency_s: float = 0.0
    """Seconds every answer waits before it is asked (any backend): the oracle as slow as a
    real VLM, for runs and fault tests that need the reasoning busy for a while."""
    oracle_wrong_keypoint_rate: float = 0.0
    oracle_wrong_tile_rate: float = 0.0
    oracle_wrong_order_rate: float = 0.0
    oracle_error_rate: float = 0.0
    """The share of motion replies that hold one error: a wrong keypoint (another mark of the
    same object) or a wrong tile (2 or more tiles away), the field chosen at random among those
    the reply sets; on top of the per-field rates."""
    oracle_seed: int = 0
    oracle_inject_first: int = 0
    """Inject errors only into the first N askings of the same question (same text, any
    image; 0 = every asking): reproduces a first wrong answer that a retry corrects."""

    def __post_init__(self) -> None:
        for name in (
            "oracle_wrong_keypoint_rate",
            "oracle_wrong_tile_rate",
            "oracle_wrong_order_rate",
            "oracle_error_rate",
        ):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} is {value}; expected a rate in [0, 1]")
        for name in ("timeout_s", "max_tokens", "max_concurrency"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} is {getattr(self, name)}; expected a positive number")
        for name in (
            "max_retries",
            "budget_calls",
            "backoff_base_s",
            "backoff_max_s",
            "added_latency_s",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} is {getattr(self, name)}; expected 0 or more")
        if self.backend == "replay" and not self.replay:
            raise ValueError('backend "replay" needs replay = "FILE" (a recorded transcript)')
        if self.replay and self.backend != "replay":
            raise ValueError(f'replay = {self.replay!r} is set; expected backend = "replay"')

    @property
    def model_name(self) -> str:
        """The model to ask: ``model`` or the backend's default."""
        return self.model or DEFAULT_MODEL[self.backend]

    @property
    def url(self) -> str:
        """The endpoint base URL: ``base_url`` or the backend's default, without a final /."""
        return (self.base_url or DEFAULT_BASE_URL.get(self.backend, "")).rstrip("/")

    @property
    def key_env(self) -> str:
        """The environment variable to read the key from ("" = send no key)."""
        if self.api_key_env is None:
            return DEFAULT_KEY_ENV.get(self.backend, "")
        return self.api_key_env
