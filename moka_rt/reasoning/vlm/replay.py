"""Answer VLM requests from a recorded transcript (see :mod:`record`).

Requests are looked up by digest. A request recorded several times is answered with its
recorded replies in order, then the last one again. When no exchange has the digest, the same
question with different images is looked up (same purpose and text; in simulation two runs of
an episode render frames that differ in a few pixels), served in the recorded order, and logged.
A request the transcript does not hold either way fails with :class:`VLMReplayMiss`, naming the
digest and the file.
"""

from __future__ import annotations

import json
import logging
import os
from collections import Counter
from pathlib import Path

from moka_rt.reasoning.vlm.base import (
    VLMConfigError,
    VLMReplayMiss,
    VLMReply,
    VLMRequest,
    canonical_request,
    request_digest,
    text_digest,
)

log = logging.getLogger(__name__)


class ReplayBackend:
    """A backend that only repeats what was recorded in ``path``."""

    name = "replay"

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._replies: dict[str, list[VLMReply]] = {}
        self._by_text: dict[str, list[VLMReply]] = {}
        self._served: Counter[str] = Counter()
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise VLMConfigError(
                f"replay file {self.path} cannot be read: {exc.strerror}"
            ) from None
        for number, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                reply = VLMReply(**record["reply"])
                digest = record["digest"]
                question = text_digest(record["request"])
            except (ValueError, KeyError, TypeError) as exc:
                raise VLMConfigError(
                    f"replay file {self.path} line {number} is not a recorded exchange "
                    f"({type(exc).__name__}: {exc}); expected a JSON object with digest and reply"
                ) from None
            self._replies.setdefault(digest, []).append(reply)
            self._by_text.setdefault(question, []).append(reply)

    def __len__(self) -> int:
        return sum(len(r) for r in self._replies.values())

    async def complete(self, request: VLMRequest) -> VLMReply:
        digest = request_digest(request)
        replies = self._replies.get(digest)
        if not replies:
            question = text_digest(canonical_request(request))
            replies = self._by_text.get(question)
            if replies:
                log.info(
                    "replay: %s request %s matched by its text (its images differ from "
                    "the recording)",
                    request.purpose,
                    digest[:12],
                )
                digest = "text:" + question
        if not replies:
            raise VLMReplayMiss(
                f"the {request.purpose} request with digest {digest} is not in the replay file "
                f"{self.path} ({len(self)} exchanges recorded); the run differs from the recorded "
                "one, so record it again with a live backend (record = FILE)"
            )
        index = min(self._served[digest], len(replies) - 1)
        self._served[digest] += 1
        recorded = replies[index]
        return VLMReply(
            text=recorded.text,
            latency_s=recorded.latency_s,
            input_tokens=recorded.input_tokens,
            output_tokens=recorded.output_tokens,
            model=recorded.model,
            backend=f"replay of {recorded.backend}",
        )
