"""The ``moka-rt collect`` subcommand: ``--tasks T[,T] --seeds A-B | --episodes N --out DIR``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from moka_rt.evaluation.cli_common import add_worker_arguments, parse_tasks
from moka_rt.evaluation.interrupt import Interrupted, run_interruptible
from moka_rt.evaluation.results import parse_seeds
from moka_rt.runtime.errors import ConfigError

DEFAULT_BASE = Path("configs/sim/collect.toml")


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="drawer_closing", help="all, or a comma list of task names")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--seeds", help="run these seeds per task: A-B (inclusive), N, or a list")
    which.add_argument(
        "--episodes", type=int, help="per task, run seeds from --first-seed up until N succeeded"
    )
    p.add_argument("--first-seed", type=int, default=1000, help="first seed for --episodes")
    p.add_argument("--out", required=True, type=Path, help="dataset folder (appended to)")
    p.add_argument(
        "--config", type=Path, default=DEFAULT_BASE, help="base runtime config of each worker"
    )
    p.add_argument(
        "--work", type=Path, help="folder for logs and episodes (default runs/collect-<time>)"
    )
    add_worker_arguments(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from moka_rt.evaluation.collect import CollectOptions, collect
    from moka_rt.runtime.config import load_config

    tasks = parse_tasks(args.tasks)
    seeds: list[int] = []
    if args.seeds is not None:
        try:
            seeds = parse_seeds(args.seeds)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    elif args.episodes < 1:
        raise ConfigError("--episodes must be at least 1")
    if args.workers < 1:
        raise ConfigError("--workers must be at least 1")
    loaded = load_config(args.config, args.overrides)
    if "recorder" not in {a for g in loaded.groups.values() for a in g.actors}:
        raise ConfigError(f"{args.config}: no group runs the recorder actor; collect needs one")
    work = args.work or Path("runs") / f"collect-{time.strftime('%Y%m%d-%H%M%S')}"
    options = CollectOptions(
        tasks=tasks,
        dataset=args.out.resolve(),
        base_config=args.config,
        out_dir=work,
        seeds=seeds,
        episodes=args.episodes or 0,
        first_seed=args.first_seed,
        workers=args.workers,
        overrides=args.overrides,
        episode_timeout_s=args.episode_timeout,
    )
    what = f"seeds {args.seeds}" if seeds else f"{args.episodes} successful episodes"
    print(
        f"collecting {', '.join(tasks)} ({what} per task) on {args.workers} workers -> "
        f"{options.dataset} (logs and episodes in {work})",
        flush=True,
    )
    try:
        summary = run_interruptible(collect(options))
    except Interrupted as exc:
        print(f"\n{exc}: the episodes merged so far stay in {options.dataset}", flush=True)
        return 130
    size = sum(f.stat().st_size for f in options.dataset.rglob("*") if f.is_file())
    minutes = summary.wall_s / 60
    print(
        f"\n{summary.kept} episodes kept of {len(summary.results)} run, {summary.frames} frames "
        f"in {minutes:.1f} min ({summary.kept / minutes:.1f} episodes/min, "
        f"{summary.frames / summary.wall_s:.1f} frames/s); dataset {options.dataset}: "
        f"{size / 1e6:.1f} MB"
    )
    errors = [r for r in summary.results if r.error]
    return 0 if summary.kept and not errors else 1
