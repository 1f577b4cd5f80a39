"""Text-prompted segmentation: the :class:`Segmenter` protocol and its two backends.

:class:`SimSegmenter` wraps an injected async callable (in simulation, the sim actor's
segmentation render mapped to object names). :class:`HttpSegmenter` talks to a segmentation
server (e.g. GroundedSAM behind :mod:`moka_rt.perception.segmenter_server`) over this contract:

``POST {base_url}/segment`` with JSON ``{"image": <base64 PNG, RGB>, "names": [<str>, ...],
"threshold": <float, optional>}`` answers ``200`` with ``{"masks": [{"name": <str>,
"score": <float, default 1>, "mask": <base64 PNG, single channel, nonzero = object, same size
as the image>, "box": [x0, y0, x1, y1] (optional, x1/y1 exclusive)}, ...]}``. A name that matches
nothing is omitted or has score 0. Errors answer ``4xx``/``5xx`` with ``{"error": <str>}``;
``429`` and ``5xx`` may carry ``Retry-After`` (seconds). The client retries ``429``, ``5xx`` and
connection failures with exponential backoff (bounded), never a request that timed out.

Every backend raises :class:`ObjectNotFoundError` when a requested name has no mask, a zero score
or an empty mask: an empty mask is never returned silently.
"""

from __future__ import annotations

import asyncio
import base64
import logging
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import httpx
import msgspec
import numpy as np

from moka_rt.perception.errors import (
    ObjectNotFoundError,
    PerceptionError,
    SegmenterError,
    SegmenterTimeoutError,
)
from moka_rt.perception.png import decode_png, encode_png

logger = logging.getLogger(__name__)

_RETRY_STATUS = frozenset({429, 500, 502, 503, 504})


@dataclass(frozen=True)
class SegmentMask:
    """One object's segmentation."""

    mask: np.ndarray
    """bool H x W, True on the object."""
    score: float
    """Confidence in 0..1 (1 for simulator masks)."""


@runtime_checkable
class Segmenter(Protocol):
    """Segments named objects in an RGB image."""

    async def segment(self, rgb: np.ndarray, names: Sequence[str]) -> dict[str, SegmentMask]:
        """A non-empty mask for every name in ``names``, or :class:`ObjectNotFoundError`."""
        ...


def check_masks(
    found: Mapping[str, SegmentMask], names: Sequence[str], shape: tuple[int, int], source: str
) -> dict[str, SegmentMask]:
    """The masks of ``names`` from ``found``, checked: right shape, non-empty, score > 0."""
    for name, entry in found.items():
        if entry.mask.shape != shape:
            raise SegmenterError(
                f"{source} returned a {entry.mask.shape} mask for {name!r}; expected {shape}"
            )
    present = [n for n, e in found.items() if e.score > 0 and bool(np.any(e.mask))]
    missing = [name for name in names if name not in present]
    if missing:
        raise ObjectNotFoundError(missing, present, source)
    return {name: found[name] for name in names}


class SimSegmenter:
    """A segmenter around ``segment_fn(names) -> {name: mask}`` (masks as arrays, nonzero =
    object, or :class:`SegmentMask`), with the same empty-mask check as every backend."""

    def __init__(
        self,
        segment_fn: Callable[[list[str]], Awaitable[Mapping[str, np.ndarray | SegmentMask]]],
        *,
        source: str = "simulator segmentation",
    ) -> None:
        self._segment_fn = segment_fn
        self._source = source

    async def segment(self, rgb: np.ndarray, names: Sequence[str]) -> dict[str, SegmentMask]:
        raw = await self._segment_fn(list(names))
        found = {
            name: value
            if isinstance(value, SegmentMask)
            else SegmentMask(np.asarray(value) != 0, 1.0)
            for name, value in raw.items()
        }
        return check_masks(found, names, rgb.shape[:2], self._source)


class _MaskEntry(msgspec.Struct):
    name: str
    score: float = 1.0
    mask: str = ""
    box: list[int] | None = None


class _Reply(msgspec.Struct):
    masks: list[_MaskEntry]


class _ErrorReply(msgspec.Struct):
    error: str


class HttpSegmenter:
    """A client of the segmentation-server contract (module docstring) over httpx."""

    def __init__(
        self,
        base_url: str,
        *,
        timeout_s: float = 30.0,
        max_retries: int = 3,
        backoff_s: float = 0.5,
        max_backoff_s: float = 8.0,
        threshold: float | None = None,
        client: httpx.AsyncClient | None = None,
        sleep: Callable[[float], Awaitable[object]] = asyncio.sleep,
    ) -> None:
        if max_retries < 0 or timeout_s <= 0:
            raise SegmenterError(
                f"need timeout_s > 0 and max_retries >= 0, got {timeout_s} and {max_retries}"
            )
        self.url = base_url.rstrip("/") + "/segment"
        self._timeout_s = timeout_s
        self._max_retries = max_retries
        self._backoff_s = backoff_s
        self._max_backoff_s = max_backoff_s
        self._threshold = threshold
        self._client = client or httpx.AsyncClient()
        self._owns_client = client is None
        self._sleep = sleep

    async def __aenter__(self) -> HttpSegmenter:
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Close the HTTP client if this segmenter created it."""
        if self._owns_client:
            await self._client.aclose()

    async def segment(self, rgb: np.ndarray, names: Sequence[str]) -> dict[str, SegmentMask]:
        # PNG coding takes milliseconds: it runs on a worker thread, off the event loop.
        png = await asyncio.to_thread(encode_png, rgb)
        body: dict[str, object] = {
            "image": base64.b64encode(png).decode("ascii"),
            "names": list(names),
        }
        if self._threshold is not None:
            body["threshold"] = self._threshold
        response = await self._post(body)
        found = await asyncio.to_thread(self._decode_reply, response.content)
        return check_masks(found, names, rgb.shape[:2], f"segmenter at {self.url}")

    def _decode_reply(self, content: bytes) -> dict[str, SegmentMask]:
        """The best-scoring non-empty mask of each name in a 200 reply."""
        source = f"segmenter at {self.url}"
        try:
            reply = msgspec.json.decode(content, type=_Reply)
        except (msgspec.DecodeError, msgspec.ValidationError) as error:
            raise SegmenterError(f"{source} sent a malformed reply: {error}") from error
        found: dict[str, SegmentMask] = {}
        for entry in reply.masks:
            known = found.get(entry.name)
            if entry.score <= 0 or not entry.mask or (known and known.score >= entry.score):
                continue
            found[entry.name] = SegmentMask(_decode_mask(entry, source), entry.score)
        return found

    async def _post(self, body: dict[str, object]) -> httpx.Response:
        attempts = self._max_retries + 1
        for attempt in range(attempts):
            retry_after = None
            try:
                response = await self._client.post(self.url, json=body, timeout=self._timeout_s)
            except (httpx.ConnectError, httpx.ConnectTimeout, httpx.RemoteProtocolError) as error:
                problem = f"connection failed ({type(error).__name__}: {error})"
            except httpx.TimeoutException as error:
                raise SegmenterTimeoutError(
                    f"segmenter at {self.url} did not answer within {self._timeout_s} s"
                ) from error
            else:
                if response.status_code == 200:
                    return response
                problem = f"HTTP {response.status_code}: {_error_text(response)}"
                if response.status_code not in _RETRY_STATUS:
                    raise SegmenterError(f"segmenter at {self.url} refused the request: {problem}")
                retry_after = _retry_after(response)
            if attempt + 1 < attempts:
                delay = min(retry_after or self._backoff_s * 2**attempt, self._max_backoff_s)
                logger.warning("segmenter %s: %s; retrying in %.2f s", self.url, problem, delay)
                await self._sleep(delay)
        raise SegmenterError(f"segmenter at {self.url} failed after {attempts} attempts: {problem}")


def _decode_mask(entry: _MaskEntry, source: str) -> np.ndarray:
    try:
        pixels = decode_png(base64.b64decode(entry.mask, validate=True))
    except (ValueError, PerceptionError) as error:
        raise SegmenterError(f"{source}: mask of {entry.name!r} is not a PNG: {error}") from error
    return (pixels != 0) if pixels.ndim == 2 else np.any(pixels != 0, axis=2)


def _error_text(response: httpx.Response) -> str:
    try:
        return msgspec.json.decode(response.content, type=_ErrorReply).error
    except (msgspec.DecodeError, msgspec.ValidationError):
        return response.text[:200] or response.reason_phrase


def _retry_after(response: httpx.Response) -> float | None:
    value = response.headers.get("retry-after", "")
    try:
        return max(float(value), 0.0)
    except ValueError:
        return None
