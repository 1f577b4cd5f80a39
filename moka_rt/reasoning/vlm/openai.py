"""OpenAI-compatible chat completions (OpenAI, Azure, vLLM, Ollama, LM Studio, OpenRouter...).

Images go as base64 ``data:`` URLs in ``image_url`` parts; the key, when configured, as a
bearer token.
"""

from __future__ import annotations

import base64
from typing import Any

from moka_rt.reasoning.vlm.base import ImagePart, Part, TextPart, VLMBadResponse, VLMRequest
from moka_rt.reasoning.vlm.http import HTTPBackend


def _part(part: Part) -> dict[str, Any]:
    if isinstance(part, ImagePart):
        data = base64.b64encode(part.png).decode("ascii")
        return {"type": "image_url", "image_url": {"url": f"data:{part.media_type};base64,{data}"}}
    return {"type": "text", "text": part.text}


class OpenAIBackend(HTTPBackend):
    """POST ``{base_url}/chat/completions``."""

    name = "openai"

    def endpoint(self) -> str:
        return f"{self.config.url}/chat/completions"

    def auth_headers(self, key: str) -> dict[str, str]:
        return {"authorization": f"Bearer {key}"} if key else {}

    def payload(self, request: VLMRequest) -> dict[str, Any]:
        messages = []
        for message in request.messages:
            texts_only = all(not isinstance(p, ImagePart) for p in message.parts)
            if message.role != "user" and texts_only:
                content: Any = "\n\n".join(p.text for p in message.parts if isinstance(p, TextPart))
            else:
                content = [_part(p) for p in message.parts]
            messages.append({"role": message.role, "content": content})
        return {
            "model": self.config.model_name,
            "messages": messages,
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
        }

    def read(self, body: Any) -> tuple[str, int, int, str]:
        choices = body.get("choices")
        if not choices:
            raise VLMBadResponse(f"openai answered without choices: {self.redact(str(body))[:300]}")
        message = choices[0]["message"]
        content = message.get("content")
        if isinstance(content, list):
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not content:
            refusal = message.get("refusal") or choices[0].get("finish_reason")
            raise VLMBadResponse(f"openai answered with an empty message ({refusal})")
        usage = body.get("usage") or {}
        return (
            content,
            usage.get("prompt_tokens", 0),
            usage.get("completion_tokens", 0),
            body.get("model", ""),
        )
