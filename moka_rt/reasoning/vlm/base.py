"""What every VLM backend speaks: requests, replies, the backend protocol, the errors.

A :class:`VLMRequest` is a list of messages, each a role and a list of parts (text, or a PNG
image as bytes). Backends turn it into their API's JSON; :func:`request_digest` names it by a
sha256 over a canonical form that holds images as their own sha256 and size, which is also what
a recording stores (never base64, never a key).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

Role = Literal["system", "user", "assistant"]
Purpose = Literal["plan", "motion", "single", "check", "other"]


@dataclass(frozen=True)
class TextPart:
    """A piece of text of a message."""

    text: str


@dataclass(frozen=True)
class ImagePart:
    """A PNG image of a message, as the file's bytes."""

    png: bytes
    media_type: str = "image/png"


Part = TextPart | ImagePart


@dataclass(frozen=True)
class Message:
    """One turn of the conversation."""

    role: Role
    parts: tuple[Part, ...]


@dataclass(frozen=True)
class VLMRequest:
    """A query to a VLM.

    ``purpose`` says which prompt this is (the oracle answers by it). ``context`` is privileged
    simulation knowledge for the oracle backend only (an ``OracleContext``); no other backend
    reads it, and it is not part of the digest or of a recording.
    """

    messages: tuple[Message, ...]
    purpose: Purpose = "other"
    context: Any = None

    @property
    def system(self) -> str:
        """The text of the system messages, joined."""
        return "\n\n".join(
            p.text
            for m in self.messages
            if m.role == "system"
            for p in m.parts
            if isinstance(p, TextPart)
        )

    def with_context(self, context: Any) -> VLMRequest:
        """This request carrying the oracle's ``context``."""
        return VLMRequest(self.messages, self.purpose, context)

    def with_messages(self, *messages: Message) -> VLMRequest:
        """This request with ``messages`` appended (e.g. a re-ask)."""
        return VLMRequest(self.messages + messages, self.purpose, self.context)


@dataclass(frozen=True)
class VLMReply:
    """A VLM's answer and what it cost."""

    text: str
    latency_s: float
    input_tokens: int
    output_tokens: int
    model: str
    backend: str


@runtime_checkable
class VLMBackend(Protocol):
    """Anything that answers VLM requests."""

    async def complete(self, request: VLMRequest) -> VLMReply:
        """Answer ``request``; raises :class:`VLMError` on failure."""
        ...


class VLMError(Exception):
    """A VLM call that did not produce a reply."""


class VLMTimeout(VLMError):
    """The endpoint did not answer within the timeout (after the allowed retries)."""


class VLMHTTPError(VLMError):
    """The endpoint answered with an HTTP error status."""

    def __init__(self, status: int, message: str) -> None:
        self.status = status
        super().__init__(message)


class VLMBadResponse(VLMError):
    """The endpoint answered 200, but the body is not a usable reply."""


class VLMBudgetExceeded(VLMError):
    """The per-episode call budget is used up."""


class VLMConfigError(VLMError):
    """The VLM configuration cannot work (missing key variable, unknown backend, no file)."""


class VLMReplayMiss(VLMError):
    """A replayed run asked something the transcript does not hold."""


def canonical_part(part: Part) -> dict[str, Any]:
    """A part as plain JSON: text as is, an image as its sha256 and size."""
    if isinstance(part, TextPart):
        return {"text": part.text}
    return {
        "image_sha256": hashlib.sha256(part.png).hexdigest(),
        "bytes": len(part.png),
        "media_type": part.media_type,
    }


def canonical_request(request: VLMRequest) -> dict[str, Any]:
    """The request as plain JSON, without image bytes and without the oracle context."""
    return {
        "purpose": request.purpose,
        "messages": [
            {"role": m.role, "parts": [canonical_part(p) for p in m.parts]}
            for m in request.messages
        ],
    }


def text_digest(canonical: dict[str, Any]) -> str:
    """sha256 (hex) of a canonical request with every image reduced to a placeholder: the same
    question about a different picture (a replay's fallback when frames differ slightly)."""
    stripped = {
        "purpose": canonical["purpose"],
        "messages": [
            {
                "role": m["role"],
                "parts": [p if "text" in p else {"image": True} for p in m["parts"]],
            }
            for m in canonical["messages"]
        ],
    }
    text = json.dumps(stripped, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def request_digest(request: VLMRequest) -> str:
    """sha256 (hex) of the canonical request: what a replay looks a reply up by."""
    canonical = json.dumps(canonical_request(request), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()
