"""Benchmark: the controller's tick lateness in realtime while everything else is busy.

A realtime runtime (sim, controller in its own process, perception + grasping, reasoning) runs
for ``--seconds``: a motion query waits on a slow VLM endpoint (a local server that answers
after 30 s), perception marks and grasp sampling run back to back, and the controller executes
motions all the time. Prints the controller's own tick-lateness figures (p50, p99, max, missed
ticks; target p99 < 2 ms and no missed tick).

    python tests/benchmarks/bench_controller.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import asyncio
import http.server
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from moka_rt import msgs  # noqa: E402
from moka_rt.runtime.bus import Bus, zenoh_config  # noqa: E402
from moka_rt.runtime.clock import RealtimeClock  # noqa: E402
from moka_rt.runtime.context import ActorContext  # noqa: E402
from moka_rt.runtime.errors import RemoteError  # noqa: E402
from moka_rt.runtime.keys import Keys  # noqa: E402

CONFIG = """
[runtime]
namespace = "benchctl"
listen = ["tcp/127.0.0.1:{port}"]
clock = "realtime"
[groups.world]
actors = ["sim"]
[groups.control]
actors = ["controller"]
realtime_priority = {priority}
[groups.eyes]
actors = ["perception", "grasping"]
[groups.brain]
actors = ["reasoning"]
[sim]
task = "gift_preparation"
[reasoning]
reasks = 0
[reasoning.vlm]
backend = "openai"
base_url = "http://127.0.0.1:{vlm}/v1"
api_key_env = ""
timeout_s = 120
max_retries = 0
"""


class SlowVLM(http.server.BaseHTTPRequestHandler):
    def do_POST(self) -> None:
        self.rfile.read(int(self.headers["Content-Length"]))
        time.sleep(30)
        body = json.dumps({"choices": [{"message": {"content": "{}"}}]}).encode()
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *_: object) -> None:
        pass


LOADS = ["vlm", "perception", "grasping", "motion"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def load(ctx: ActorContext, seconds: float) -> dict[str, int]:
    counts = {"marks": 0, "marks_occluded": 0, "grasps": 0, "motions": 0, "vlm_pending": 0}
    end = time.monotonic() + seconds
    marks = await ctx.call(
        "perception",
        "marks",
        msgs.MarksRequest(object_grasped="perfume", object_unattached="gift_box"),
        msgs.MarksReply,
        timeout=30,
    )

    async def vlm() -> None:
        while time.monotonic() < end:
            goal = await ctx.start_goal(
                "reasoning",
                "motion",
                msgs.MotionQuery(
                    subtask_index=1,
                    subtask=msgs.PlannedSubtask(
                        instruction="put the perfume in the box",
                        object_grasped="perfume",
                        object_unattached="gift_box",
                    ),
                    annotated_png=marks.annotated_png,
                    markset=marks.markset,
                    intrinsics=marks.frame.intrinsics,
                    extrinsics=marks.frame.extrinsics,
                ),
                result_type=msgs.MotionAnswer,
            )
            counts["vlm_pending"] += 1
            try:
                await goal.result(timeout=max(0.1, end - time.monotonic()))
            except Exception:  # the goal outlives the benchmark: cancel it
                await goal.cancel()

    async def perceive() -> None:
        while time.monotonic() < end:
            try:
                await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(object_grasped="perfume", object_unattached="gift_box"),
                    msgs.MarksReply,
                    timeout=30,
                )
            except RemoteError:  # the moving arm hides an object now and then
                counts["marks_occluded"] += 1
            counts["marks"] += 1

    async def grasp() -> None:
        mask = next(m for m in marks.masks if m.name == "perfume")
        while time.monotonic() < end:
            await ctx.call(
                "grasping",
                "propose",
                msgs.GraspRequest(
                    depth=marks.frame.depth,
                    intrinsics=marks.frame.intrinsics,
                    extrinsics=marks.frame.extrinsics,
                    box=mask.box,
                    mask=mask.mask,
                ),
                msgs.GraspReply,
                timeout=30,
            )
            counts["grasps"] += 1

    async def move() -> None:
        poses = [[0.35, -0.35, 0.5], [0.6, -0.35, 0.5]]
        k = 0
        while time.monotonic() < end:
            path = [
                msgs.PathPoseMsg(position=poses[k % 2], yaw=0.0, gripper=0.08, phase="transport")
            ]
            goal = await ctx.start_goal(
                "controller",
                "execute",
                msgs.ExecuteRequest(path=path),
                result_type=msgs.MotionResult,
            )
            await goal.result(timeout=60)
            counts["motions"] += 1
            k += 1

    loads = {"vlm": vlm, "perception": perceive, "grasping": grasp, "motion": move}
    await asyncio.gather(*(loads[name]() for name in LOADS))
    return counts


async def main_async(seconds: float, priority: int) -> None:
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), SlowVLM)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = free_port()
    cfg = Path(tempfile.mkdtemp()) / "bench.toml"
    cfg.write_text(CONFIG.format(port=port, vlm=server.server_port, priority=priority))
    proc = subprocess.Popen(
        [sys.executable, "-m", "moka_rt.cli", "run", str(cfg)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    bus = Bus.open(
        zenoh_config(mode="client", connect=[f"tcp/127.0.0.1:{port}"]), asyncio.get_running_loop()
    )
    ctx = ActorContext(
        name="bench", group="bench", bus=bus, keys=Keys("benchctl"), clock=RealtimeClock()
    )
    metrics = ctx.subscribe("metrics/controller", msgs.Metrics)
    try:
        await ctx.wait_for_actors(
            ["sim", "controller", "perception", "grasping", "reasoning"], timeout=120
        )
        await asyncio.sleep(2.0)
        await ctx.call("controller", "reset_stats", msgs.Empty(), msgs.Empty)
        counts = await load(ctx, seconds)
        await asyncio.sleep(1.5)
        after = metrics.latest().values
        ticks = after["ticks"]
        print(
            f"realtime, controller realtime_priority {priority}, {seconds:.0f} s under load: "
            f"{counts['marks']} perception marks, "
            f"{counts['grasps']} grasp samplings, {counts['motions']} motions, "
            f"{counts['vlm_pending']} VLM queries pending 30 s each"
        )
        print(
            f"controller ticks {ticks:.0f} (5 Hz); tick lateness under load: "
            f"p50 {after['tick_lateness_ms.p50']:.2f} ms, p99 "
            f"{after['tick_lateness_ms.p99']:.2f} ms, max {after['tick_lateness_ms.max']:.2f}"
            f" ms; missed ticks {after['missed_ticks']:.0f} (targets: p99 < 2 ms, none missed)"
        )
    finally:
        await ctx.close()
        bus.close()
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=20)
        server.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument(
        "--load", default=",".join(LOADS), help="comma list of the loads to run (default all)"
    )
    parser.add_argument(
        "--priority",
        type=int,
        default=50,
        help="the controller group's realtime_priority (0 = normal scheduler)",
    )
    args = parser.parse_args()
    LOADS[:] = [name for name in args.load.split(",") if name]
    asyncio.run(main_async(args.seconds, args.priority))


if __name__ == "__main__":
    main()
