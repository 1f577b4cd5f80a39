"""Record VLM exchanges as JSON lines, for replay and for reports.

Each line holds the request digest, the request in canonical form (text as is, images as their
sha256 and size: never base64, never a key, never the oracle's context), the reply text,
latency, token counts, backend and model.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from moka_rt.reasoning.vlm.base import (
    VLMBackend,
    VLMReply,
    VLMRequest,
    canonical_request,
    request_digest,
)


def exchange_record(request: VLMRequest, reply: VLMReply) -> dict[str, Any]:
    """The JSON line written for one exchange."""
    return {
        "digest": request_digest(request),
        "recorded_at": time.time(),
        "request": canonical_request(request),
        "reply": asdict(reply),
    }


class RecordingBackend:
    """Passes requests to ``inner`` and appends each successful exchange to ``path``."""

    def __init__(self, inner: VLMBackend, path: str | os.PathLike[str]) -> None:
        self.inner = inner
        self.path = Path(path)
        self._lock = threading.Lock()

    async def complete(self, request: VLMRequest) -> VLMReply:
        reply = await self.inner.complete(request)
        line = json.dumps(exchange_record(request, reply), sort_keys=True) + "\n"
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a", encoding="utf-8") as out:
                out.write(line)
        return reply

    async def aclose(self) -> None:
        close = getattr(self.inner, "aclose", None)
        if close is not None:
            await close()
