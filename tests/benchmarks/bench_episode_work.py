"""Where the time of ``perception/marks`` goes, in a real runtime: the runtime's own work per
subtask that ``moka-rt eval`` reports ("runtime's own work per subtask attempt") is mostly the
marks call, so this splits it into its stages.

Starts ``moka-rt run CONFIG`` the way an eval worker does (lockstep clock, no job, the
orchestrator idle), one runtime per ``--runtime-tree`` (a checkout, e.g. a copy of the tree
before a change), all at once, and makes the requests from a client in turns, so every tree
sees the same load:

1. with the lockstep physics running (the controller's commands keep the world stepping as
   fast as they come, as during an eval), then with the measured runtime's controller
   stopped during its turn (its world waits at the barrier while the others' step: what
   holding the world during the marks would give), then with every controller stopped, the
   wall time of ``perception/marks`` end to end (what the orchestrator's
   ``marks_s`` measures, for the config's first subtask), with and without the frame's RGB
   in the reply, and the stages perception reports in its reply (``timings``); the sim's
   ``capture`` as perception made it before (segmentation kept, then ``sim/segment``) and as
   it makes it now (``segment`` names: one call), RGB-D alone, and a small request's round
   trip;
2. the CPU time of every process per request, physics idle (background subtracted): unlike
   wall times on a shared machine, these hardly depend on the load;
3. in this process: the marks computation and its PNG encoding on the last frame (also with
   libpng's row filters, as before), the msgpack coding of the frame and of the reply, and the
   top camera's render (RGB + depth, + segmentation).

A tree without a field of a request (an older checkout) ignores it: its ``segment=names``
capture is a plain RGB-D capture, its ``frame_rgb=false`` marks a full reply.

Run: ``python tests/benchmarks/bench_episode_work.py [--config configs/sim/drawer_closing.toml]
[--runs 20] [--runtime-tree DIR ...]`` (default: one runtime of this tree).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np

from moka_rt import msgs
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import RealtimeClock
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.keys import Keys

REPO = Path(__file__).resolve().parents[2]
NO_ARRAY = msgs.Array(data=b"", shape=[0], dtype="|u1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def runtime_argv(config: Path, port: int, namespace: str, tree: Path = REPO) -> list[str]:
    """``moka-rt run`` as an eval worker, but with idle ticks as fast as the CPU allows (where
    the tree's controller can stand by at all): the physics runs during the measurement, as it
    does for another worker's motion during an eval."""
    sets = [
        f"runtime.namespace={namespace}",
        f'runtime.listen=["tcp/127.0.0.1:{port}"]',
        'runtime.clock="lockstep"',
        'runtime.job=""',
        "runtime.job_timeout_s=0",
        "orchestrator.run_on_start=false",
        "orchestrator.video_hz=0",
    ]
    if "lockstep_idle_speed" in (tree / "actors" / "controller.py").read_text():
        sets.append("controller.lockstep_idle_speed=0")
    argv = [sys.executable, "-m", "moka_rt.cli", "run", str(config)]
    for s in sets:
        argv += ["--set", s]
    return argv


class Figures:
    """Milliseconds by (row, column), printed as a table of medians and p90s."""

    def __init__(self) -> None:
        self.values: dict[str, dict[str, list[float]]] = {}
        self.columns: list[str] = []
        self.reply: msgs.MarksReply | None = None
        """The last marks reply that carried the frame's RGB."""

    def add(self, row: str, column: str, ms: float) -> None:
        if column not in self.columns:
            self.columns.append(column)
        self.values.setdefault(row, {}).setdefault(column, []).append(ms)

    def print(self, title: str) -> None:
        print(title)
        width = max(len(row) for row in self.values) + 2
        print(" " * width + "".join(f"{c[-26:]:>28s}" for c in self.columns))
        for row, by_column in self.values.items():
            cells = []
            for column in self.columns:
                values = by_column.get(column)
                if not values:
                    cells.append(f"{'-':>28s}")
                    continue
                median, p90 = np.percentile(values, [50, 90])
                cells.append(f"{f'{median:.1f} / {p90:.1f} ms (n={len(values)})':>28s}")
            print(f"  {row:{width - 2}s}" + "".join(cells))


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (0 once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def process_names(launcher: int) -> dict[int, str]:
    """The launcher (router) and its children, the process groups, by pid: name."""
    names = {launcher: "launcher+router"}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != launcher:
                continue
            with open(f"/proc/{entry}/cmdline") as f:
                argv = f.read().split("\0")
        except (FileNotFoundError, ProcessLookupError, ValueError):
            continue
        group = argv[argv.index("--group") + 1] if "--group" in argv else argv[-1]
        names[int(entry)] = group
    return names


class Runtime:
    """One ``moka-rt run`` from a source tree, and a client context on it."""

    def __init__(self, tree: Path, config: Path, label: str) -> None:
        self.tree = tree
        self.label = label
        self.port = free_port()
        self.namespace = f"bench{os.getpid()}x{self.port}"
        env = dict(os.environ)
        env["PYTHONPATH"] = str(tree)
        self.proc = subprocess.Popen(
            runtime_argv(config, self.port, self.namespace, tree),
            cwd=tree,
            env=env,
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.bus: Bus | None = None
        self.ctx: ActorContext | None = None
        self.controller_pid = 0

    async def connect(self) -> ActorContext:
        self.bus = Bus.open(
            zenoh_config(mode="client", connect=[f"tcp/127.0.0.1:{self.port}"], lease_ms=2000),
            asyncio.get_running_loop(),
        )
        self.ctx = ActorContext(
            name="bench",
            group="bench",
            bus=self.bus,
            keys=Keys(self.namespace),
            clock=RealtimeClock(),
        )
        await self.ctx.wait_for_actors(["sim", "perception", "controller", "orchestrator"], 180)
        info = await self.ctx.call("controller", "_info", msgs.Empty(), msgs.ActorInfo)
        self.controller_pid = info.pid
        return self.ctx

    async def close(self) -> None:
        if self.ctx is not None:
            await self.ctx.close()
        if self.bus is not None:
            self.bus.close()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def requests(
    subtask: msgs.PlannedSubtask, names: list[str], seq: Callable[[], int]
) -> list[tuple[str, str, str, Callable[[], Any], type]]:
    """(label, actor, method, request factory, reply type) of every request timed; ``seq``
    gives the seq of the last frame captured with its segmentation."""
    marks = msgs.MarksRequest(
        object_grasped=subtask.object_grasped, object_unattached=subtask.object_unattached
    )
    no_rgb = msgs.MarksRequest(
        object_grasped=subtask.object_grasped,
        object_unattached=subtask.object_unattached,
        frame_rgb=False,
    )
    return [
        ("perception/marks (end to end)", "perception", "marks", lambda: marks, msgs.MarksReply),
        (
            "perception/marks frame_rgb=false (as the orchestrator)",
            "perception",
            "marks",
            lambda: no_rgb,
            msgs.MarksReply,
        ),
        (
            "sim/capture segmentation=true",
            "sim",
            "capture",
            lambda: msgs.CaptureRequest(segmentation=True),
            msgs.CameraFrame,
        ),
        (
            "sim/segment frame_seq of that frame",
            "sim",
            "segment",
            lambda: msgs.SegmentRequest(names=names, frame_seq=seq()),
            msgs.SegmentReply,
        ),
        (
            "sim/capture segment=names (one call for both)",
            "sim",
            "capture",
            lambda: msgs.CaptureRequest(segment=names),
            msgs.CameraFrame,
        ),
        (
            "sim/capture segmentation=false publish=false",
            "sim",
            "capture",
            lambda: msgs.CaptureRequest(publish=False),
            msgs.CameraFrame,
        ),
        (
            "sim/task (a small request: the round trip alone)",
            "sim",
            "task",
            msgs.Empty,
            msgs.TaskInfo,
        ),
    ]


async def measure(
    runtimes: list[Runtime], runs: int, condition: str, *, hold_own: bool = False
) -> msgs.MarksReply:
    """Time each request ``runs`` times on every runtime, in turns (so every runtime sees the
    same load), print the figures, return a marks reply that carries the frame's RGB.
    ``hold_own``: stop the measured runtime's controller during its turn (its world then
    waits at the lockstep barrier) while the others keep stepping theirs."""
    tables = {}
    last: dict[str, msgs.CameraFrame] = {}
    for rt in runtimes:
        assert rt.ctx is not None
        info = await rt.ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo, timeout=30)
        subtask = info.subtasks[0]
        names = [n for n in (subtask.object_grasped, subtask.object_unattached) if n]
        last[rt.label] = msgs.CameraFrame(
            camera="",
            stamp_ns=0,
            seq=-1,
            rgb=NO_ARRAY,
            depth=NO_ARRAY,
            intrinsics=[],
            extrinsics=[],
        )
        tables[rt.label] = requests(subtask, names, lambda label=rt.label: last[label].seq)
    print(f"\n{info.task} seed {info.seed}, subtask 1 marks {names}; {condition}")
    live = Figures()
    for turn in range(runs + 1):  # the first turn warms up: GL, publishers, imports
        for rt in runtimes[turn % len(runtimes) :] + runtimes[: turn % len(runtimes)]:
            assert rt.ctx is not None
            if hold_own:
                os.kill(rt.controller_pid, signal.SIGSTOP)
                await asyncio.sleep(0.3)  # the period under way ends
            try:
                await one_turn(rt, tables[rt.label], turn, live, last)
            finally:
                if hold_own:
                    os.kill(rt.controller_pid, signal.SIGCONT)
    live.print("client side, median / p90 of the wall time per request, by runtime tree:")
    assert live.reply is not None
    return live.reply


async def one_turn(
    rt: Runtime,
    table: list[tuple[str, str, str, Callable[[], Any], type]],
    turn: int,
    live: Figures,
    last: dict[str, msgs.CameraFrame],
) -> None:
    """Every request of ``table`` once on ``rt``, timed unless ``turn`` is the warm-up (0)."""
    assert rt.ctx is not None
    for label, actor, method, make, reply_type in table:
        start = time.perf_counter()
        answer = await rt.ctx.call(actor, method, make(), reply_type, timeout=30)
        if turn > 0:
            live.add(label, rt.label, _ms(start))
        if isinstance(answer, msgs.CameraFrame):
            last[rt.label] = answer
        if isinstance(answer, msgs.MarksReply) and turn > 0:
            if answer.frame.rgb.data:
                live.reply = answer
            for stage, seconds in answer.timings.items():
                live.add(
                    f"  perception's {stage} (both marks requests' replies)",
                    rt.label,
                    seconds * 1e3,
                )


async def cpu_per_request(runtimes: list[Runtime], runs: int) -> None:
    """CPU time per request of each process of each runtime and of this client (the caller,
    as the orchestrator is), physics idle: the background of an idle window of the same length
    is subtracted. Unlike wall times, these hardly depend on the machine's load."""
    print("\nCPU ms per request, physics idle, by process (total: every process and the caller):")
    for rt in runtimes:
        await cpu_of_runtime(rt, runs)


async def cpu_of_runtime(rt: Runtime, runs: int) -> None:
    """:func:`cpu_per_request` of one runtime."""
    ctx = rt.ctx
    assert ctx is not None
    names = process_names(rt.proc.pid)
    names[os.getpid()] = "caller"
    info = await ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo, timeout=30)
    subtask = info.subtasks[0]
    marked = [n for n in (subtask.object_grasped, subtask.object_unattached) if n]

    def marks(frame_rgb: bool) -> Callable[[], Awaitable[Any]]:
        request = msgs.MarksRequest(
            object_grasped=subtask.object_grasped,
            object_unattached=subtask.object_unattached,
            frame_rgb=frame_rgb,
        )
        return lambda: ctx.call("perception", "marks", request, msgs.MarksReply, timeout=30)

    def capture(request: msgs.CaptureRequest) -> Callable[[], Awaitable[Any]]:
        return lambda: ctx.call("sim", "capture", request, msgs.CameraFrame, timeout=30)

    async def capture_then_segment() -> None:
        frame = await capture(msgs.CaptureRequest(segmentation=True))()
        segment = msgs.SegmentRequest(names=marked, frame_seq=frame.seq)
        await ctx.call("sim", "segment", segment, msgs.SegmentReply, timeout=30)

    table: list[tuple[str, Callable[[], Awaitable[Any]]]] = [
        ("perception/marks", marks(True)),
        ("perception/marks frame_rgb=false", marks(False)),
        ("sim/capture segmentation=true, sim/segment", capture_then_segment),
        ("sim/capture segment=names", capture(msgs.CaptureRequest(segment=marked))),
        ("sim/capture publish=false (RGB-D only)", capture(msgs.CaptureRequest(publish=False))),
        ("sim/task", lambda: ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo)),
    ]
    print(f"  {rt.label}:")
    for label, action in table:
        before = {pid: process_cpu_s(pid) for pid in names}
        start = time.perf_counter()
        for _ in range(runs):
            await action()
        busy = time.perf_counter() - start
        during = {pid: process_cpu_s(pid) - before[pid] for pid in names}
        before = {pid: process_cpu_s(pid) for pid in names}
        await asyncio.sleep(busy)
        idle = {pid: process_cpu_s(pid) - before[pid] for pid in names}
        cells = [
            f"{names[pid]} {(during[pid] - idle[pid]) * 1e3 / runs:.1f}"
            for pid in sorted(names, key=lambda p: names[p])
            if abs(during[pid] - idle[pid]) * 1e3 / runs >= 0.5
        ]
        total = sum(during.values()) - sum(idle.values())
        print(f"    {label:44s} total {total * 1e3 / runs:5.1f}: " + ", ".join(cells))


def local_figures(reply: msgs.MarksReply, subtask: msgs.PlannedSubtask, runs: int) -> None:
    """The marks computation and the message coding of ``reply`` in this process."""
    import cv2

    from moka_rt.perception.annotate import annotate_subtask
    from moka_rt.perception.png import encode_png

    local = Figures()
    rgb = reply.frame.rgb.to_numpy()
    masks = {m.name: m.mask.to_numpy().astype(bool) for m in reply.masks}
    frame_bytes = msgs.encode(reply.frame)
    reply_bytes = msgs.encode(reply)
    for _ in range(runs):
        start = time.perf_counter()
        annotated = annotate_subtask(rgb, masks, subtask.object_grasped, subtask.object_unattached)
        local.add("marks compute + PNG (annotate_subtask)", "wall", _ms(start))
        start = time.perf_counter()
        encode_png(annotated.rgb)
        local.add("  of which PNG encode", "wall", _ms(start))
        bgr = cv2.cvtColor(annotated.rgb, cv2.COLOR_RGB2BGR)
        start = time.perf_counter()
        cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        local.add("  PNG encode with libpng's row filters (before)", "wall", _ms(start))
        start = time.perf_counter()
        msgs.decode(msgs.encode(reply.frame), msgs.CameraFrame)
        local.add(
            f"CameraFrame encode+decode ({len(frame_bytes) / 1e6:.2f} MB)", "wall", _ms(start)
        )
        start = time.perf_counter()
        msgs.decode(msgs.encode(reply), msgs.MarksReply)
        local.add(f"MarksReply encode+decode ({len(reply_bytes) / 1e6:.2f} MB)", "wall", _ms(start))
    local.print("\nthis process, on the frame of the last marks reply:")
    print(f"  annotated PNG {len(reply.annotated_png) / 1e3:.0f} kB")


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3


def render_figures(task: str, seed: int, runs: int) -> None:
    from moka_rt.sim.world import SimWorld

    world = SimWorld(task, seed)
    figures = Figures()
    world.render_with_segmentation("top")
    for _ in range(runs):
        start = time.perf_counter()
        world.render("top")
        figures.add("render RGB + depth", "wall", _ms(start))
        start = time.perf_counter()
        world.render_with_segmentation("top")
        figures.add("render RGB + depth + segmentation", "wall", _ms(start))
    world.close()
    figures.print(f"this process, SimWorld({task!r}, {seed}) top camera 640x480, no runtime:")


async def run(args: argparse.Namespace) -> tuple[msgs.MarksReply, msgs.PlannedSubtask]:
    trees = args.runtime_tree or [REPO]
    runtimes = [Runtime(t, args.config, f"{i}:{t.name}") for i, t in enumerate(trees)]
    try:
        for rt in runtimes:
            await rt.connect()
        reply = await measure(runtimes, args.runs, "lockstep physics running")
        # Without the controller's commands the lockstep world advances one period per
        # barrier timeout only: the same requests while the measured runtime's world waits
        # (the others' keep stepping), then with every world waiting.
        await measure(
            runtimes, args.runs, "the measured runtime's controller stopped", hold_own=True
        )
        pids = [rt.controller_pid for rt in runtimes]
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        try:
            await measure(runtimes, args.runs, "controllers stopped, physics idle")
            await cpu_per_request(runtimes, args.runs)
        finally:
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
        assert runtimes[0].ctx is not None
        task = await runtimes[0].ctx.call("sim", "task", msgs.Empty(), msgs.TaskInfo)
        return reply, task.subtasks[0]
    finally:
        for rt in runtimes:
            await rt.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=REPO / "configs/sim/drawer_closing.toml")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument(
        "--runtime-tree",
        type=Path,
        action="append",
        help="a source tree to run a runtime from (repeat: one runtime each, measured in "
        "turns); default this tree",
    )
    args = parser.parse_args()
    reply, subtask = asyncio.run(run(args))
    local_figures(reply, subtask, args.runs)
    sim = tomllib.loads(args.config.read_text()).get("sim", {})
    render_figures(sim.get("task", "drawer_closing"), sim.get("seed", 0), args.runs)


if __name__ == "__main__":
    main()
