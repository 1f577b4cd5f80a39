"""``moka-rt collect``: successful simulated MOKA episodes (oracle VLM, lockstep) recorded into
a LeRobot dataset. Each worker is an evaluation worker runtime of ``configs/sim/collect.toml``
(the recorder added) writing its own dataset shard; at the end the shards' episodes are
appended to the output dataset in task and seed order, without re-encoding."""

from __future__ import annotations

import asyncio
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from moka_rt.evaluation.results import EpisodeResult
from moka_rt.evaluation.runner import ACTORS, EvalOptions, Worker
from moka_rt.runtime.errors import CallError, GoalError

COLLECT_ACTORS = (*ACTORS, "recorder")


@dataclass
class CollectOptions:
    tasks: list[str]
    dataset: Path
    base_config: Path
    out_dir: Path
    """Work folder: worker logs, episode folders, the dataset shards."""
    seeds: list[int] = field(default_factory=list)
    """Run exactly these seeds per task; or, when empty:"""
    episodes: int = 0
    """keep collecting per task, seeds from ``first_seed`` up, until this many succeeded
    (at most ``max_tries_factor`` times as many tries)."""
    first_seed: int = 1000
    max_tries_factor: int = 3
    workers: int = 2
    overrides: list[str] = field(default_factory=list)
    episode_timeout_s: float = 600.0


@dataclass(frozen=True)
class CollectSummary:
    results: list[EpisodeResult]
    kept: int
    """Episodes appended to the dataset."""
    frames: int
    wall_s: float


class _Jobs:
    """The (task, seed) episodes to run: a fixed list, or per task seeds counting up until
    enough succeeded (successes + episodes in flight never exceed the target)."""

    def __init__(self, options: CollectOptions) -> None:
        self.options = options
        self.fixed = [(t, s) for t in options.tasks for s in options.seeds]
        self.next_seed = dict.fromkeys(options.tasks, options.first_seed)
        self.kept = dict.fromkeys(options.tasks, 0)
        self.running = dict.fromkeys(options.tasks, 0)
        self.tries = dict.fromkeys(options.tasks, 0)

    @property
    def total(self) -> int:
        return len(self.fixed) or self.options.episodes * len(self.options.tasks)

    def take(self) -> tuple[str, int] | None:
        if self.options.seeds:
            return self.fixed.pop(0) if self.fixed else None
        limit = self.options.episodes * self.options.max_tries_factor
        for task in self.options.tasks:
            wanted = self.options.episodes - self.kept[task] - self.running[task]
            if wanted > 0 and self.tries[task] < limit:
                seed = self.next_seed[task]
                self.next_seed[task] += 1
                self.running[task] += 1
                self.tries[task] += 1
                return task, seed
        return None

    def done(self, task: str, success: bool) -> None:
        if not self.options.seeds:
            self.running[task] -= 1
        self.kept[task] += success


class _Progress:
    """A bar of kept episodes against the target, one line per finished episode."""

    def __init__(self, total: int, stream=None) -> None:
        self.total = max(total, 1)
        self.kept = self.done = 0
        self.started = time.monotonic()
        self.stream = stream or sys.stdout

    def update(self, result: EpisodeResult) -> None:
        self.done += 1
        self.kept += result.success
        filled = round(30 * min(self.kept, self.total) / self.total)
        elapsed = time.monotonic() - self.started
        rate = self.kept / elapsed * 60 if elapsed > 0 else 0.0
        mark = "kept" if result.success else "ERR " if result.error else "drop"
        outcome = " ".join(s.outcome.replace("_failure", "") for s in result.subtasks)
        self.stream.write(
            f"[{'#' * filled}{'.' * (30 - filled)}] kept {self.kept}/{self.total} of "
            f"{self.done} | {mark} {result.task} seed {result.seed}: {outcome or result.error} "
            f"({result.duration_s:.0f} s) | {elapsed:.0f} s, {rate:.1f} episodes/min\n"
        )
        self.stream.flush()


async def collect(options: CollectOptions) -> CollectSummary:
    """Run the episodes on ``options.workers`` worker runtimes and build the dataset."""
    from moka_rt.dataset import DatasetReader
    from moka_rt.dataset.merge import append_datasets

    options.out_dir.mkdir(parents=True, exist_ok=True)
    shards = options.out_dir / "shards"
    eval_options = EvalOptions(
        tasks=options.tasks,
        seeds=options.seeds,
        base_config=options.base_config,
        out_dir=options.out_dir,
        workers=options.workers,
        overrides=options.overrides,
        episode_timeout_s=options.episode_timeout_s,
        actors=COLLECT_ACTORS,
        recorder_shards=shards,
    )
    jobs = _Jobs(options)
    progress = _Progress(jobs.total)
    results: list[EpisodeResult] = []
    started = time.monotonic()

    async def work(index: int) -> None:
        worker = Worker(index, eval_options, "")
        try:
            await worker.start()
            while (job := jobs.take()) is not None:
                task, seed = job
                t0 = time.monotonic()
                try:
                    result = await worker.episode(task, seed)
                except (CallError, GoalError, TimeoutError) as exc:
                    result = EpisodeResult(
                        task=task,
                        seed=seed,
                        success=False,
                        subtasks=[],
                        duration_s=time.monotonic() - t0,
                        error=f"{type(exc).__name__}: {exc}",
                    )
                    await worker.stop()
                    worker = Worker(index, eval_options, "")
                    await worker.start()
                jobs.done(task, result.success)
                results.append(result)
                progress.update(result)
        finally:
            await worker.stop()

    count = max(1, min(options.workers, jobs.total))
    await asyncio.gather(*(work(i) for i in range(count)))
    sources = sorted(p for p in shards.glob("worker*") if (p / "meta" / "info.json").exists())
    task_order = {t: i for i, t in enumerate(options.tasks)}
    before = len(DatasetReader(options.dataset)) if (options.dataset / "meta").exists() else 0
    kept = append_datasets(
        options.dataset,
        sources,
        order=lambda meta: (task_order.get(meta.task_name, len(task_order)), meta.seed),
    )
    shutil.rmtree(shards, ignore_errors=True)
    frames = 0
    if kept:
        frames = sum(e.length for e in DatasetReader(options.dataset).episodes[before:])
    return CollectSummary(
        results=results, kept=len(kept), frames=frames, wall_s=time.monotonic() - started
    )
