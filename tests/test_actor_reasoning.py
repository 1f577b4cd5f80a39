"""The ``reasoning`` actor over real Zenoh with a slow VLM endpoint: a pending query never
blocks the actor (it keeps answering), and cancelling the goal ends it at once."""

from __future__ import annotations

import http.server
import json
import threading
import time

import pytest

from moka_rt import msgs
from moka_rt.runtime import GoalError
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000

[groups.brain]
actors = ["reasoning"]

[reasoning.vlm]
backend = "openai"
model = "slow-1"
base_url = "http://127.0.0.1:{vlm}/v1"
api_key_env = ""
timeout_s = 60
max_retries = 0
"""


class _SlowVLM(http.server.BaseHTTPRequestHandler):
    def do_POST(self) -> None:
        self.rfile.read(int(self.headers["Content-Length"]))
        time.sleep(20)
        body = json.dumps({"choices": [{"message": {"content": "[]"}}]}).encode()
        try:
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
        except BrokenPipeError:
            pass

    def log_message(self, *_: object) -> None:
        pass


async def test_a_slow_vlm_blocks_nothing_and_the_goal_cancels(tmp_path):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _SlowVLM)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = free_port()
    ns = f"r{port}"
    cfg = write_config(tmp_path / "r.toml", CONFIG.format(ns=ns, port=port, vlm=server.server_port))
    try:
        async with router(port):
            with spawn(group_process(cfg, "brain")):
                async with client_context(port, ns) as ctx:
                    await ctx.wait_for_actors(["reasoning"], timeout=60)
                    goal = await ctx.start_goal(
                        "reasoning",
                        "plan",
                        msgs.PlanRequest(instruction="close the drawer", image_png=b"\x89PNG"),
                        result_type=msgs.PlanAnswer,
                    )
                    started = time.monotonic()
                    for _ in range(5):
                        info = await ctx.call(
                            "reasoning", "_info", msgs.Empty(), msgs.ActorInfo, timeout=1.0
                        )
                        assert "plan" in info.methods
                    assert time.monotonic() - started < 3.0, "the event loop was blocked"
                    assert not goal.done
                    cancelled_at = time.monotonic()
                    await goal.cancel(timeout=5)
                    with pytest.raises(GoalError) as ended:
                        await goal.result(timeout=2)
                    assert ended.value.status == "cancelled"
                    assert time.monotonic() - cancelled_at < 2.0
    finally:
        server.shutdown()
