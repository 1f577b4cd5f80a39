"""The HTTP machinery the API backends share: key, timeout, retries, concurrency, usage.

A backend subclass says only where to post (:meth:`HTTPBackend.endpoint`), which headers carry
the key, how a request becomes its API's JSON and how its answer is read. This module posts
with bounded retries (exponential backoff with jitter on 429, 5xx and transport errors, the
server's ``Retry-After`` honoured), at most ``max_concurrency`` calls at a time, and times each
call. The key is read from the environment variable the config names; it is sent in a header
and removed from every message this module writes or raises.
"""

from __future__ import annotations

import asyncio
import email.utils
import logging
import os
import random
import time
from abc import ABC, abstractmethod
from datetime import UTC, datetime
from typing import Any, ClassVar

import httpx

from moka_rt.reasoning.vlm.base import (
    VLMBadResponse,
    VLMConfigError,
    VLMError,
    VLMHTTPError,
    VLMReply,
    VLMRequest,
    VLMTimeout,
)
from moka_rt.reasoning.vlm.config import VLMConfig

log = logging.getLogger(__name__)

REDACTED = "[redacted]"


def read_key(config: VLMConfig) -> str:
    """The API key from the variable ``config.key_env`` ("" when no key is configured)."""
    name = config.key_env
    if not name:
        return ""
    value = os.environ.get(name, "")
    if not value:
        raise VLMConfigError(
            f"the environment variable {name} (api_key_env) that should hold the "
            f"{config.backend} API key is not set or empty"
        )
    return value


def retry_after_s(value: str | None, now: datetime | None = None) -> float | None:
    """Seconds to wait from a ``Retry-After`` header (delta-seconds or an HTTP-date)."""
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - (now or datetime.now(UTC))).total_seconds())


class HTTPBackend(ABC):
    """A VLM reached over HTTP with JSON bodies."""

    name: ClassVar[str]

    def __init__(self, config: VLMConfig, *, client: httpx.AsyncClient | None = None) -> None:
        self.config = config
        self._key = read_key(config)
        self._client = client
        self._semaphore = asyncio.Semaphore(config.max_concurrency)
        self._rng = random.Random()

    @abstractmethod
    def endpoint(self) -> str:
        """The URL to post a request to."""

    @abstractmethod
    def auth_headers(self, key: str) -> dict[str, str]:
        """The headers that carry ``key`` (and any API version header)."""

    @abstractmethod
    def payload(self, request: VLMRequest) -> dict[str, Any]:
        """The API's JSON body for ``request``."""

    @abstractmethod
    def read(self, body: Any) -> tuple[str, int, int, str]:
        """(text, input tokens, output tokens, model) from a 2xx JSON body, or
        :class:`VLMBadResponse`."""

    def redact(self, text: str) -> str:
        """``text`` with the key removed."""
        return text.replace(self._key, REDACTED) if self._key else text

    async def complete(self, request: VLMRequest) -> VLMReply:
        """Post ``request`` (retrying as configured) and read the reply."""
        payload = self.payload(request)
        async with self._semaphore:
            start = time.monotonic()
            body = await self._post(payload)
            latency = time.monotonic() - start
        try:
            text, input_tokens, output_tokens, model = self.read(body)
        except (KeyError, IndexError, TypeError, AttributeError, ValueError) as exc:
            raise VLMBadResponse(
                f"{self.name} answered with JSON of an unexpected shape "
                f"({type(exc).__name__}: {self.redact(str(exc))}): "
                f"{self.redact(str(body))[:300]}"
            ) from None
        return VLMReply(
            text=self.redact(text),
            latency_s=latency,
            input_tokens=int(input_tokens),
            output_tokens=int(output_tokens),
            model=model or self.config.model_name,
            backend=self.name,
        )

    async def aclose(self) -> None:
        """Close the HTTP client."""
        if self._client is not None:
            await self._client.aclose()
            self._client = None

    def _backoff_s(self, attempt: int) -> float:
        cap = min(self.config.backoff_max_s, self.config.backoff_base_s * 2**attempt)
        return cap * (0.5 + 0.5 * self._rng.random())

    async def _post(self, payload: dict[str, Any]) -> Any:
        if self._client is None:
            self._client = httpx.AsyncClient()
        url = self.endpoint()
        headers = {"content-type": "application/json", **self.auth_headers(self._key)}
        attempts = self.config.max_retries + 1
        where = f"{self.name} endpoint {self.redact(url)}"
        for attempt in range(1, attempts + 1):
            delay = self._backoff_s(attempt - 1)
            try:
                async with asyncio.timeout(self.config.timeout_s):
                    response = await self._client.post(
                        url, json=payload, headers=headers, timeout=self.config.timeout_s
                    )
            except (TimeoutError, httpx.TimeoutException):
                error: VLMError = VLMTimeout(
                    f"{where} did not answer within timeout_s={self.config.timeout_s} s "
                    f"(attempt {attempt} of {attempts})"
                )
            except httpx.TransportError as exc:
                error = VLMError(
                    f"{where} could not be reached (attempt {attempt} of {attempts}): "
                    f"{type(exc).__name__}: {self.redact(str(exc))}"
                )
            else:
                status = response.status_code
                if 200 <= status < 300:
                    try:
                        return response.json()
                    except ValueError:
                        raise VLMBadResponse(
                            f"{where} answered HTTP {status} with a body that is not JSON: "
                            f"{self.redact(response.text[:300])!r}"
                        ) from None
                error = VLMHTTPError(
                    status,
                    f"{where} answered HTTP {status} (attempt {attempt} of {attempts}): "
                    f"{self.redact(response.text[:300])}",
                )
                if status != 429 and status < 500:
                    raise error
                asked = retry_after_s(response.headers.get("retry-after"))
                if asked is not None:
                    if asked > self.config.max_retry_after_s:
                        raise VLMHTTPError(
                            status,
                            f"{where} asks to retry after {asked:.0f} s, more than "
                            f"max_retry_after_s={self.config.max_retry_after_s}",
                        )
                    delay = asked
            if attempt == attempts:
                raise error
            log.warning("%s; retrying in %.2f s", error, delay)
            await asyncio.sleep(delay)
        raise AssertionError("unreachable: the loop returns or raises")
