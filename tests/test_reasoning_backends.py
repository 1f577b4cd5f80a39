"""VLM backends against a local stdlib HTTP server speaking each API: success, usage, retries
(429 with Retry-After, 5xx), timeouts, bad bodies, the concurrency limit, the key kept secret,
record and replay, the budget and the factory."""

from __future__ import annotations

import asyncio
import base64
import json
import logging
import threading
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from email.utils import format_datetime
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from moka_rt.reasoning.vlm.anthropic import AnthropicBackend
from moka_rt.reasoning.vlm.base import (
    ImagePart,
    Message,
    TextPart,
    VLMBadResponse,
    VLMBudgetExceeded,
    VLMConfigError,
    VLMError,
    VLMHTTPError,
    VLMReplayMiss,
    VLMRequest,
    VLMTimeout,
    request_digest,
)
from moka_rt.reasoning.vlm.budget import BudgetedBackend
from moka_rt.reasoning.vlm.config import VLMConfig
from moka_rt.reasoning.vlm.factory import make_backend
from moka_rt.reasoning.vlm.gemini import GeminiBackend
from moka_rt.reasoning.vlm.http import HTTPBackend, retry_after_s
from moka_rt.reasoning.vlm.openai import OpenAIBackend
from moka_rt.reasoning.vlm.record import RecordingBackend
from moka_rt.reasoning.vlm.replay import ReplayBackend

KEY_ENV = "MOKA_RT_TEST_VLM_KEY"
KEY = "sk-test-5EcR3t-9f8e7d6c5b4a"
PNG = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4


@dataclass
class Reply:
    status: int = 200
    body: Any = None
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    echo_key: bool = False
    """Put the request's auth header values into the body (a server that leaks the key)."""


@dataclass
class Seen:
    path: str
    headers: dict[str, str]
    body: Any
    at: float


class ScriptedServer:
    """An HTTP server on 127.0.0.1 (free port) answering POSTs from a script, in order (the last
    entry repeats), recording what it was sent."""

    def __init__(self, script: list[Reply]) -> None:
        self.script = list(script)
        self.seen: list[Seen] = []
        self.active = 0
        self.max_active = 0
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                length = int(self.headers.get("content-length", 0))
                raw = self.rfile.read(length)
                with server.lock:
                    server.seen.append(
                        Seen(
                            self.path,
                            {k.lower(): v for k, v in self.headers.items()},
                            json.loads(raw),
                            time.monotonic(),
                        )
                    )
                    reply = server.script.pop(0) if len(server.script) > 1 else server.script[0]
                    server.active += 1
                    server.max_active = max(server.max_active, server.active)
                time.sleep(reply.delay_s)
                body = reply.body
                if reply.echo_key:
                    body = {"error": {"message": "bad key", "echo": dict(self.headers.items())}}
                data = body if isinstance(body, bytes) else json.dumps(body).encode()
                try:
                    self.send_response(reply.status)
                    for name, value in reply.headers.items():
                        self.send_header(name, value)
                    self.send_header("content-type", "application/json")
                    self.send_header("content-length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass
                finally:
                    with server.lock:
                        server.active -= 1

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def serve() -> Iterator[Any]:
    servers: list[ScriptedServer] = []

    def start(*script: Reply) -> ScriptedServer:
        servers.append(ScriptedServer(list(script)))
        return servers[-1]

    yield start
    for server in servers:
        server.close()


@pytest.fixture(autouse=True)
def key_in_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(KEY_ENV, KEY)


def ok_body(api: str, text: str = "The answer is P1.") -> dict[str, Any]:
    if api == "openai":
        return {
            "model": "gpt-test",
            "choices": [{"message": {"role": "assistant", "content": text}}],
            "usage": {"prompt_tokens": 123, "completion_tokens": 45},
        }
    if api == "anthropic":
        return {
            "model": "claude-test",
            "content": [{"type": "text", "text": text}],
            "usage": {"input_tokens": 123, "output_tokens": 45},
            "stop_reason": "end_turn",
        }
    return {
        "modelVersion": "gemini-test",
        "candidates": [{"content": {"role": "model", "parts": [{"text": text}]}}],
        "usageMetadata": {"promptTokenCount": 123, "candidatesTokenCount": 45},
    }


EMPTY_BODY = {
    "openai": {"choices": [], "usage": {}},
    "anthropic": {"content": [], "stop_reason": "max_tokens"},
    "gemini": {"candidates": [], "promptFeedback": {"blockReason": "SAFETY"}},
}
BACKENDS: dict[str, type[HTTPBackend]] = {
    "openai": OpenAIBackend,
    "anthropic": AnthropicBackend,
    "gemini": GeminiBackend,
}
APIS = sorted(BACKENDS)


def config(api: str, url: str, **changes: Any) -> VLMConfig:
    values: dict[str, Any] = {
        "backend": api,
        "base_url": url,
        "api_key_env": KEY_ENV,
        "model": "test-model",
        "timeout_s": 5.0,
        "max_retries": 2,
        "backoff_base_s": 0.01,
        "backoff_max_s": 0.05,
    }
    values.update(changes)
    return VLMConfig(**values)


def request(text: str = "Which mark is the handle?") -> VLMRequest:
    return VLMRequest(
        (
            Message("system", (TextPart("You pick marks."),)),
            Message("user", (TextPart(text), ImagePart(PNG))),
            Message("assistant", (TextPart("P1"),)),
            Message("user", (TextPart("Again, please."),)),
        ),
        "motion",
    )


@pytest.mark.parametrize("api", APIS)
async def test_success_reads_text_usage_and_sends_the_api_shape(serve: Any, api: str) -> None:
    server = serve(Reply(body=ok_body(api)))
    backend = BACKENDS[api](config(api, server.url))
    reply = await backend.complete(request())
    await backend.aclose()
    assert reply.text == "The answer is P1."
    assert (reply.input_tokens, reply.output_tokens) == (123, 45)
    assert reply.model.endswith("-test") and reply.backend == api
    assert reply.latency_s > 0
    seen = server.seen[0]
    image = base64.b64encode(PNG).decode()
    if api == "openai":
        assert seen.path == "/chat/completions"
        assert seen.headers["authorization"] == f"Bearer {KEY}"
        assert [m["role"] for m in seen.body["messages"]] == ["system", "user", "assistant", "user"]
        part = seen.body["messages"][1]["content"][1]
        assert part == {"type": "image_url", "image_url": {"url": f"data:image/png;base64,{image}"}}
        assert seen.body["model"] == "test-model" and seen.body["max_tokens"] == 1024
    elif api == "anthropic":
        assert seen.path == "/v1/messages"
        assert seen.headers["x-api-key"] == KEY and seen.headers["anthropic-version"]
        assert seen.body["system"] == "You pick marks."
        assert [m["role"] for m in seen.body["messages"]] == ["user", "assistant", "user"]
        block = seen.body["messages"][0]["content"][1]
        assert block == {
            "type": "image",
            "source": {"type": "base64", "media_type": "image/png", "data": image},
        }
    else:
        assert seen.path == "/v1beta/models/test-model:generateContent"
        assert "key=" not in seen.path and seen.headers["x-goog-api-key"] == KEY
        assert seen.body["systemInstruction"] == {"parts": [{"text": "You pick marks."}]}
        assert [c["role"] for c in seen.body["contents"]] == ["user", "model", "user"]
        assert seen.body["contents"][0]["parts"][1] == {
            "inline_data": {"mime_type": "image/png", "data": image}
        }


@pytest.mark.parametrize("api", APIS)
async def test_429_waits_as_long_as_retry_after_says(serve: Any, api: str) -> None:
    server = serve(
        Reply(429, {"error": "slow down"}, {"Retry-After": "0.4"}), Reply(body=ok_body(api))
    )
    # A long backoff would show if Retry-After were ignored.
    backend = BACKENDS[api](config(api, server.url, backoff_base_s=3.0, backoff_max_s=3.0))
    reply = await backend.complete(request())
    await backend.aclose()
    gap = server.seen[1].at - server.seen[0].at
    assert reply.text == "The answer is P1."
    assert 0.38 <= gap < 1.5


def test_retry_after_http_date() -> None:
    now = datetime(2024, 7, 1, 12, 0, 0, tzinfo=UTC)
    assert retry_after_s(format_datetime(now + timedelta(seconds=3), usegmt=True), now) == 3.0
    assert retry_after_s(format_datetime(now - timedelta(seconds=3), usegmt=True), now) == 0.0
    assert retry_after_s("2", now) == 2.0
    assert retry_after_s("soon", now) is None and retry_after_s(None) is None


async def test_429_with_http_date_retry_after_is_honoured(serve: Any) -> None:
    when = format_datetime(datetime.now(UTC) + timedelta(seconds=1), usegmt=True)
    server = serve(Reply(429, {}, {"Retry-After": when}), Reply(body=ok_body("openai")))
    backend = OpenAIBackend(config("openai", server.url, backoff_base_s=5.0, backoff_max_s=5.0))
    await backend.complete(request())
    await backend.aclose()
    assert server.seen[1].at - server.seen[0].at < 2.0


async def test_retry_after_longer_than_allowed_gives_up(serve: Any) -> None:
    server = serve(Reply(429, {}, {"Retry-After": "3600"}))
    backend = OpenAIBackend(config("openai", server.url, max_retry_after_s=10))
    with pytest.raises(VLMHTTPError, match="retry after 3600 s") as info:
        await backend.complete(request())
    await backend.aclose()
    assert info.value.status == 429 and len(server.seen) == 1


@pytest.mark.parametrize("api", APIS)
async def test_500_then_success(serve: Any, api: str) -> None:
    server = serve(
        Reply(500, {"error": "boom"}), Reply(503, {"error": "busy"}), Reply(body=ok_body(api))
    )
    backend = BACKENDS[api](config(api, server.url))
    reply = await backend.complete(request())
    await backend.aclose()
    assert reply.text == "The answer is P1." and len(server.seen) == 3


async def test_retries_are_bounded(serve: Any) -> None:
    server = serve(Reply(502, {"error": "bad gateway"}))
    backend = OpenAIBackend(config("openai", server.url, max_retries=2))
    with pytest.raises(VLMHTTPError, match="HTTP 502 \\(attempt 3 of 3\\)") as info:
        await backend.complete(request())
    await backend.aclose()
    assert info.value.status == 502 and len(server.seen) == 3


async def test_client_errors_are_not_retried(serve: Any) -> None:
    server = serve(Reply(400, {"error": {"message": "model not found"}}))
    backend = OpenAIBackend(config("openai", server.url))
    with pytest.raises(VLMHTTPError, match="model not found") as info:
        await backend.complete(request())
    await backend.aclose()
    assert info.value.status == 400 and len(server.seen) == 1


@pytest.mark.parametrize("api", APIS)
async def test_timeout(serve: Any, api: str) -> None:
    server = serve(Reply(body=ok_body(api), delay_s=1.5))
    backend = BACKENDS[api](config(api, server.url, timeout_s=0.2, max_retries=1))
    start = time.monotonic()
    with pytest.raises(VLMTimeout, match=r"did not answer within timeout_s=0\.2 s"):
        await backend.complete(request())
    await backend.aclose()
    assert time.monotonic() - start < 1.2
    assert len(server.seen) == 2


@pytest.mark.parametrize("api", APIS)
async def test_malformed_body(serve: Any, api: str) -> None:
    server = serve(Reply(body=b"<html>gateway</html>"))
    backend = BACKENDS[api](config(api, server.url))
    with pytest.raises(VLMBadResponse, match="not JSON"):
        await backend.complete(request())
    await backend.aclose()


@pytest.mark.parametrize("api", APIS)
async def test_empty_answer(serve: Any, api: str) -> None:
    server = serve(Reply(body=EMPTY_BODY[api]))
    backend = BACKENDS[api](config(api, server.url))
    with pytest.raises(VLMBadResponse, match=f"{api} answered without"):
        await backend.complete(request())
    await backend.aclose()


async def test_unexpected_shape_is_a_bad_response(serve: Any) -> None:
    server = serve(Reply(body={"choices": [{"no_message": 1}]}))
    backend = OpenAIBackend(config("openai", server.url))
    with pytest.raises(VLMBadResponse, match="unexpected shape"):
        await backend.complete(request())
    await backend.aclose()


async def test_unreachable_endpoint() -> None:
    server = ScriptedServer([Reply()])
    url = server.url
    server.close()
    backend = OpenAIBackend(config("openai", url, max_retries=1))
    with pytest.raises(VLMError, match="could not be reached \\(attempt 2 of 2\\)"):
        await backend.complete(request())
    await backend.aclose()


async def test_concurrency_limit(serve: Any) -> None:
    server = serve(Reply(body=ok_body("openai"), delay_s=0.15))
    backend = OpenAIBackend(config("openai", server.url, max_concurrency=2))
    start = time.monotonic()
    replies = await asyncio.gather(*(backend.complete(request(f"q{i}")) for i in range(4)))
    elapsed = time.monotonic() - start
    await backend.aclose()
    assert len(replies) == 4 and server.max_active == 2
    assert elapsed >= 0.3


def test_missing_key_variable_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(KEY_ENV)
    with pytest.raises(VLMConfigError, match=f"environment variable {KEY_ENV}"):
        OpenAIBackend(config("openai", "http://127.0.0.1:9"))


async def test_no_key_configured_sends_no_auth(serve: Any) -> None:
    server = serve(Reply(body=ok_body("openai")))
    backend = OpenAIBackend(config("openai", server.url, api_key_env=""))
    await backend.complete(request())
    await backend.aclose()
    assert "authorization" not in server.seen[0].headers


@pytest.mark.parametrize("api", APIS)
async def test_the_key_appears_nowhere(
    serve: Any, api: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)
    server = serve(
        Reply(500, echo_key=True),
        Reply(401, echo_key=True),
        Reply(body=ok_body(api, text=f"echo {KEY}")),
    )
    record = tmp_path / "transcript.jsonl"
    cfg = config(api, server.url, max_retries=1, record=str(record))
    backend = make_backend(cfg)
    texts = []
    with pytest.raises(VLMHTTPError) as info:
        await backend.complete(request())
    texts += [str(info.value), repr(info.value), "".join(traceback.format_exception(info.value))]
    reply = await backend.complete(request("second"))
    texts += [reply.text, repr(reply), repr(backend), repr(cfg), caplog.text, record.read_text()]
    await backend.aclose()
    assert any(KEY in json.dumps(s.headers) for s in server.seen), "the key was sent"
    assert "[redacted]" in str(info.value)
    for text in texts:
        assert KEY not in text


async def test_record_then_replay(serve: Any, tmp_path: Path) -> None:
    server = serve(Reply(body=ok_body("openai", "first")), Reply(body=ok_body("openai", "second")))
    path = tmp_path / "run.jsonl"
    live = RecordingBackend(OpenAIBackend(config("openai", server.url)), path)
    recorded = [await live.complete(request("a")), await live.complete(request("b"))]
    await live.aclose()
    content = path.read_text()
    assert base64.b64encode(PNG).decode()[:40] not in content
    line = json.loads(content.splitlines()[0])
    assert line["digest"] == request_digest(request("a"))
    assert line["request"]["messages"][1]["parts"][1]["bytes"] == len(PNG)
    assert line["reply"]["backend"] == "openai"

    replay = make_backend(VLMConfig(backend="replay", replay=str(path)))
    again = [await replay.complete(request("a")), await replay.complete(request("b"))]
    assert [r.text for r in again] == [r.text for r in recorded] == ["first", "second"]
    assert again[0].backend == "replay of openai" and again[0].model == "gpt-test"
    unseen = request("never asked")
    with pytest.raises(VLMReplayMiss) as info:
        await replay.complete(unseen)
    assert request_digest(unseen) in str(info.value) and str(path) in str(info.value)


def test_digest_ignores_the_oracle_context_but_not_the_image() -> None:
    base = request()
    with_context = VLMRequest(base.messages, base.purpose, context={"secret": "truth"})
    other_image = VLMRequest(
        (
            base.messages[0],
            Message("user", (TextPart("Which mark is the handle?"), ImagePart(PNG + b"x"))),
            *base.messages[2:],
        ),
        "motion",
    )
    assert request_digest(base) == request_digest(with_context)
    assert request_digest(base) != request_digest(other_image)


def test_replay_file_errors(tmp_path: Path) -> None:
    with pytest.raises(VLMConfigError, match="cannot be read"):
        ReplayBackend(tmp_path / "missing.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"digest": "x"}\n')
    with pytest.raises(VLMConfigError, match="line 1 is not a recorded exchange"):
        ReplayBackend(bad)


async def test_budget_per_episode(serve: Any) -> None:
    server = serve(Reply(body=ok_body("openai")))
    backend = make_backend(config("openai", server.url, budget_calls=2))
    assert isinstance(backend, BudgetedBackend)
    await backend.complete(request())
    await backend.complete(request())
    with pytest.raises(VLMBudgetExceeded, match="budget of 2 calls"):
        await backend.complete(request())
    backend.new_episode()
    assert backend.remaining == 2
    await backend.complete(request())
    await backend.aclose()
    assert len(server.seen) == 3


def test_config_errors() -> None:
    with pytest.raises(ValueError, match='needs replay = "FILE"'):
        VLMConfig(backend="replay")
    with pytest.raises(ValueError, match="expected a rate in"):
        VLMConfig(oracle_wrong_keypoint_rate=1.5)
    assert VLMConfig(backend="anthropic").key_env == "ANTHROPIC_API_KEY"
    assert VLMConfig(backend="gemini").url == "https://generativelanguage.googleapis.com"


async def test_added_latency_delays_every_answer(serve: Any) -> None:
    server = serve(Reply(body=ok_body("openai")))
    backend = make_backend(config("openai", server.url, added_latency_s=0.3))
    started = time.monotonic()
    reply = await backend.complete(request())
    await backend.aclose()
    assert server.seen[0].at - started >= 0.3
    assert reply.latency_s >= 0.3 and reply.text == "The answer is P1."
    with pytest.raises(ValueError, match="added_latency_s is -1"):
        VLMConfig(added_latency_s=-1)
