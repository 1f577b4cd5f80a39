"""Anthropic Messages API.

System text goes in the top-level ``system`` field, images as base64 ``image`` source blocks;
the key in ``x-api-key`` with an ``anthropic-version`` header. Consecutive turns of the same
role are merged, as the API wants user and assistant turns to alternate.
"""

from __future__ import annotations

import base64
from typing import Any

from moka_rt.reasoning.vlm.base import ImagePart, Part, VLMBadResponse, VLMRequest
from moka_rt.reasoning.vlm.http import HTTPBackend

ANTHROPIC_VERSION = "2023-06-01"


def _block(part: Part) -> dict[str, Any]:
    if isinstance(part, ImagePart):
        data = base64.b64encode(part.png).decode("ascii")
        return {
            "type": "image",
            "source": {"type": "base64", "media_type": part.media_type, "data": data},
        }
    return {"type": "text", "text": part.text}


class AnthropicBackend(HTTPBackend):
    """POST ``{base_url}/v1/messages``."""

    name = "anthropic"

    def endpoint(self) -> str:
        return f"{self.config.url}/v1/messages"

    def auth_headers(self, key: str) -> dict[str, str]:
        headers = {"anthropic-version": ANTHROPIC_VERSION}
        if key:
            headers["x-api-key"] = key
        return headers

    def payload(self, request: VLMRequest) -> dict[str, Any]:
        messages: list[dict[str, Any]] = []
        for message in request.messages:
            if message.role == "system":
                continue
            blocks = [_block(p) for p in message.parts]
            if messages and messages[-1]["role"] == message.role:
                messages[-1]["content"].extend(blocks)
            else:
                messages.append({"role": message.role, "content": blocks})
        body: dict[str, Any] = {
            "model": self.config.model_name,
            "max_tokens": self.config.max_tokens,
            "temperature": self.config.temperature,
            "messages": messages,
        }
        if request.system:
            body["system"] = request.system
        return body

    def read(self, body: Any) -> tuple[str, int, int, str]:
        blocks = body.get("content")
        if not isinstance(blocks, list):
            raise VLMBadResponse(
                f"anthropic answered without content: {self.redact(str(body))[:300]}"
            )
        text = "".join(b.get("text", "") for b in blocks if b.get("type") == "text")
        if not text:
            raise VLMBadResponse(
                f"anthropic answered without text (stop_reason {body.get('stop_reason')!r})"
            )
        usage = body.get("usage") or {}
        return (
            text,
            usage.get("input_tokens", 0),
            usage.get("output_tokens", 0),
            body.get("model", ""),
        )
