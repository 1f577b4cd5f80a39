"""Google Gemini ``generateContent``.

Images go as ``inline_data`` parts, system text as ``systemInstruction``, assistant turns as
role ``model``; the key in the ``x-goog-api-key`` header (never in the URL).
"""

from __future__ import annotations

import base64
from typing import Any

from moka_rt.reasoning.vlm.base import ImagePart, Part, VLMBadResponse, VLMRequest
from moka_rt.reasoning.vlm.http import HTTPBackend


def _part(part: Part) -> dict[str, Any]:
    if isinstance(part, ImagePart):
        data = base64.b64encode(part.png).decode("ascii")
        return {"inline_data": {"mime_type": part.media_type, "data": data}}
    return {"text": part.text}


class GeminiBackend(HTTPBackend):
    """POST ``{base_url}/v1beta/models/{model}:generateContent``."""

    name = "gemini"

    def endpoint(self) -> str:
        return f"{self.config.url}/v1beta/models/{self.config.model_name}:generateContent"

    def auth_headers(self, key: str) -> dict[str, str]:
        return {"x-goog-api-key": key} if key else {}

    def payload(self, request: VLMRequest) -> dict[str, Any]:
        contents = [
            {
                "role": "model" if m.role == "assistant" else "user",
                "parts": [_part(p) for p in m.parts],
            }
            for m in request.messages
            if m.role != "system"
        ]
        body: dict[str, Any] = {
            "contents": contents,
            "generationConfig": {
                "temperature": self.config.temperature,
                "maxOutputTokens": self.config.max_tokens,
            },
        }
        if request.system:
            body["systemInstruction"] = {"parts": [{"text": request.system}]}
        return body

    def read(self, body: Any) -> tuple[str, int, int, str]:
        candidates = body.get("candidates")
        if not candidates:
            feedback = self.redact(str(body.get("promptFeedback", {})))[:200]
            raise VLMBadResponse(f"gemini answered without candidates (promptFeedback {feedback})")
        parts = candidates[0].get("content", {}).get("parts", [])
        text = "".join(p.get("text", "") for p in parts)
        if not text:
            reason = candidates[0].get("finishReason")
            raise VLMBadResponse(f"gemini answered without text (finishReason {reason!r})")
        usage = body.get("usageMetadata") or {}
        return (
            text,
            usage.get("promptTokenCount", 0),
            usage.get("candidatesTokenCount", 0),
            body.get("modelVersion", ""),
        )
