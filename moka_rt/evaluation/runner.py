"""``moka-rt eval``: MOKA episodes in parallel worker runtimes (each its own key namespace and
router port, clock ``lockstep``), driven through ``orchestrator/episode`` goals, with a progress
line per episode and the results written as they come (JSON, atomically)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec

from moka_rt import msgs
from moka_rt.episode.record import EpisodeRecord, write_atomic
from moka_rt.evaluation.results import EpisodeResult, SubtaskResult, from_record
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import RealtimeClock
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.errors import CallError, GoalError
from moka_rt.runtime.keys import Keys

ABLATIONS: dict[str, list[str]] = {
    "none": [],
    "no-hierarchy": ["orchestrator.hierarchy=false"],
    "no-point-descriptions": ["reasoning.point_descriptions=false"],
    "no-cot": ["reasoning.chain_of_thought=false"],
}
MODES: dict[str, list[str]] = {
    "zero-shot": [],
    "in-context": ['reasoning.mode="in-context"'],
}
ACTORS = ("sim", "perception", "grasping", "reasoning", "controller", "orchestrator")
POLICY_ACTORS = ("sim", "policy", "orchestrator")
"""The actors of a policy worker (``moka-rt eval --policy``): the student replaces reasoning,
grasping and the controller."""


@dataclass
class EvalOptions:
    tasks: list[str]
    seeds: list[int]
    base_config: Path
    out_dir: Path
    mode: str = "zero-shot"
    ablation: str = "none"
    workers: int = 2
    overrides: list[str] = field(default_factory=list)
    json_path: Path | None = None
    episode_timeout_s: float = 600.0
    examples_dir: str = ""
    resume: bool = False
    actors: tuple[str, ...] = ACTORS
    """The actors each worker runtime must have before it gets episodes."""
    recorder_shards: Path | None = None
    """Collection: worker ``i`` records into ``recorder_shards / f"worker{i}"``."""


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Worker:
    """One runtime (``moka-rt run`` of the base config in lockstep, no job) and a client."""

    def __init__(self, index: int, options: EvalOptions, examples_dir: str) -> None:
        self.index = index
        self.options = options
        self.port = _free_port()
        self.namespace = f"eval{os.getpid()}w{index}"
        self.examples_dir = examples_dir
        self.process: asyncio.subprocess.Process | None = None
        self.ctx: ActorContext | None = None
        self.bus: Bus | None = None
        self.log_path = options.out_dir / f"worker{index}.log"

    @property
    def shard(self) -> Path | None:
        """The dataset this worker's recorder writes (collection only)."""
        shards = self.options.recorder_shards
        return None if shards is None else shards / f"worker{self.index}"

    def argv(self) -> list[str]:
        o = self.options
        reasoning = (
            [
                f'reasoning.examples_dir="{self.examples_dir}"',
                *MODES[o.mode],
                *ABLATIONS[o.ablation],
            ]
            if "reasoning" in o.actors
            else []
        )
        recording = [f'recorder.root="{self.shard}"'] if self.shard is not None else []
        sets = [
            f"runtime.namespace={self.namespace}",
            f'runtime.listen=["tcp/127.0.0.1:{self.port}"]',
            'runtime.clock="lockstep"',
            'runtime.job=""',
            "runtime.job_timeout_s=0",
            "orchestrator.run_on_start=false",
            "orchestrator.video_hz=0",
            f'orchestrator.output_dir="{o.out_dir / "episodes"}"',
            f'orchestrator.examples_dir="{self.examples_dir}"',
            *reasoning,
            *recording,
            *o.overrides,
        ]
        argv = [sys.executable, "-m", "moka_rt.cli", "run", str(o.base_config)]
        for s in sets:
            argv += ["--set", s]
        return argv

    async def start(self) -> None:
        log = open(self.log_path, "ab")  # noqa: SIM115 - handed to the child process
        self.process = await asyncio.create_subprocess_exec(
            *self.argv(),
            stdout=log,
            stderr=asyncio.subprocess.STDOUT,
            stdin=asyncio.subprocess.DEVNULL,
            start_new_session=True,
        )
        log.close()
        conf = zenoh_config(mode="client", connect=[f"tcp/127.0.0.1:{self.port}"], lease_ms=2000)
        self.bus = Bus.open(conf, asyncio.get_running_loop())
        self.ctx = ActorContext(
            name=f"eval-{self.index}",
            group="eval",
            bus=self.bus,
            keys=Keys(self.namespace),
            clock=RealtimeClock(),
        )
        await self.ctx.wait_for_actors(list(self.options.actors), timeout=120)

    async def episode(self, task: str, seed: int) -> EpisodeResult:
        assert self.ctx is not None
        goal = await self.ctx.start_goal(
            "orchestrator",
            "episode",
            msgs.EpisodeRequest(task=task, seed=seed),
            result_type=msgs.EpisodeResult,
            timeout=30,
        )
        try:
            result = await goal.result(timeout=self.options.episode_timeout_s)
        except GoalError:
            if not goal.done:
                with contextlib.suppress(CallError, GoalError):
                    await goal.cancel()
            raise
        record = msgspec.json.decode(result.record_json, type=EpisodeRecord)
        return from_record(record, result.folder, 0)

    async def stop(self) -> None:
        if self.ctx is not None:
            await self.ctx.close()
        if self.bus is not None:
            self.bus.close()
        proc = self.process
        if proc is not None and proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                await asyncio.wait_for(proc.wait(), 15)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                await proc.wait()


class Progress:
    """A progress line per finished episode, with a bar."""

    def __init__(self, total: int, stream=None) -> None:
        self.total = total
        self.done = 0
        self.ok = 0
        self.started = time.monotonic()
        self.stream = stream or sys.stdout

    def update(self, result: EpisodeResult) -> None:
        self.done += 1
        self.ok += result.success
        width = 30
        filled = round(width * self.done / self.total)
        elapsed = time.monotonic() - self.started
        eta = elapsed / self.done * (self.total - self.done)
        outcomes = " ".join(s.outcome.replace("_failure", "") for s in result.subtasks)
        mark = "ok " if result.success else "ERR" if result.error else "-- "
        self.stream.write(
            f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
            f"success {self.ok}/{self.done} | {mark} {result.task} seed "
            f"{result.seed}: {outcomes or result.error} "
            f"({result.duration_s:.0f} s) | {elapsed:.0f} s, eta {eta:.0f} s\n"
        )
        self.stream.flush()


def _expected_subtasks(task: str) -> int:
    from moka_rt.sim.tasks import get_task

    return len(get_task(task).subtasks)


async def evaluate(options: EvalOptions) -> list[EpisodeResult]:
    options.out_dir.mkdir(parents=True, exist_ok=True)
    examples = options.examples_dir or (
        str(options.out_dir / "examples") if options.mode == "in-context" else ""
    )
    jobs = [(task, seed) for task in options.tasks for seed in options.seeds]
    results: list[EpisodeResult] = []
    if options.resume and options.json_path and options.json_path.exists():
        results = msgspec.json.decode(options.json_path.read_bytes(), type=list[EpisodeResult])
        finished = {(r.task, r.seed) for r in results if not r.error}
        results = [r for r in results if (r.task, r.seed) in finished]
        jobs = [j for j in jobs if j not in finished]
        print(f"resuming: {len(finished)} episodes done, {len(jobs)} to go", flush=True)
    queue: asyncio.Queue[tuple[str, int]] = asyncio.Queue()
    for job in jobs:
        queue.put_nowait(job)
    progress = Progress(len(jobs))
    lock = asyncio.Lock()

    async def save(result: EpisodeResult) -> None:
        async with lock:
            results.append(result)
            progress.update(result)
            if options.json_path:
                write_atomic(
                    options.json_path, msgspec.json.format(msgspec.json.encode(results), indent=1)
                )

    async def work(index: int) -> None:
        worker = Worker(index, options, examples)
        try:
            await worker.start()
            while not queue.empty():
                task, seed = queue.get_nowait()
                started = time.monotonic()
                try:
                    result = await worker.episode(task, seed)
                    result.subtasks = _pad(result.subtasks, _expected_subtasks(task))
                except (CallError, GoalError, TimeoutError) as exc:
                    result = EpisodeResult(
                        task=task,
                        seed=seed,
                        success=False,
                        subtasks=_pad([], _expected_subtasks(task)),
                        duration_s=time.monotonic() - started,
                        error=f"{type(exc).__name__}: {exc}",
                    )
                    await worker.stop()
                    worker = Worker(index, options, examples)
                    await worker.start()
                await save(result)
        finally:
            await worker.stop()

    count = max(1, min(options.workers, len(jobs)))
    await asyncio.gather(*(work(i) for i in range(count)))
    order = {job: i for i, job in enumerate((t, s) for t in options.tasks for s in options.seeds)}
    results.sort(key=lambda r: order.get((r.task, r.seed), 0))
    return results


def _pad(subtasks: list[SubtaskResult], count: int) -> list[SubtaskResult]:
    out = list(subtasks)
    while len(out) < count:
        out.append(SubtaskResult(index=len(out), instruction="", outcome="not_run", attempts=0))
    return out
