"""The ``moka-rt eval`` subcommand."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from moka_rt.evaluation.cli_common import add_worker_arguments, parse_tasks
from moka_rt.evaluation.interrupt import Interrupted, run_interruptible
from moka_rt.evaluation.results import (
    failure_chart,
    failure_table,
    parse_seeds,
    runtime_summary,
    success_table,
)
from moka_rt.evaluation.runner import ABLATIONS, ACTORS, MODES, POLICY_ACTORS, EvalOptions, evaluate
from moka_rt.runtime.errors import ConfigError

DEFAULT_BASE = Path("configs/sim/drawer_closing.toml")
POLICY_BASE = Path("configs/sim/policy_eval.toml")


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="all", help="all, or a comma list of task names")
    p.add_argument("--seeds", default="100-109", help="A-B (inclusive), N, or a comma list")
    p.add_argument("--mode", choices=list(MODES), default="zero-shot")
    p.add_argument("--ablation", choices=list(ABLATIONS), default="none")
    p.add_argument("--json", type=Path, help="write one record per episode here")
    p.add_argument(
        "--out",
        type=Path,
        help="folder for episodes, logs and the chart (default runs/eval-<time>)",
    )
    p.add_argument(
        "--config",
        type=Path,
        help=f"base runtime config of each worker (default {DEFAULT_BASE}, with --policy "
        f"{POLICY_BASE})",
    )
    p.add_argument(
        "--policy",
        type=Path,
        help="evaluate this distilled student checkpoint (moka-rt train) instead of MOKA",
    )
    p.add_argument("--examples", default="", help="in-context example store to use")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the finished episodes of --json and run the rest",
    )
    add_worker_arguments(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from moka_rt.runtime.config import load_config

    tasks = parse_tasks(args.tasks)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if args.workers < 1:
        raise ConfigError("--workers must be at least 1")
    overrides = list(args.overrides)
    if args.policy is not None:
        if args.mode != "zero-shot" or args.ablation != "none":
            raise ConfigError("--policy: --mode and --ablation apply to MOKA, not to a student")
        if not args.policy.is_file():
            raise ConfigError(f"--policy: no checkpoint file {args.policy}")
        overrides.insert(0, f'policy.checkpoint="{args.policy.resolve()}"')
    config = args.config or (POLICY_BASE if args.policy is not None else DEFAULT_BASE)
    load_config(config, overrides)  # fail fast on a bad base config or override
    out = args.out or Path("runs") / f"eval-{time.strftime('%Y%m%d-%H%M%S')}"
    options = EvalOptions(
        tasks=tasks,
        seeds=seeds,
        base_config=config,
        out_dir=out,
        mode=args.mode,
        ablation=args.ablation,
        workers=args.workers,
        overrides=overrides,
        json_path=args.json or out / "results.json",
        episode_timeout_s=args.episode_timeout,
        examples_dir=args.examples,
        resume=args.resume,
        actors=POLICY_ACTORS if args.policy is not None else ACTORS,
    )
    started = time.monotonic()
    what = f"student {args.policy}" if args.policy else f"{args.mode}, ablation {args.ablation}"
    print(
        f"evaluating {len(tasks)} tasks x {len(seeds)} seeds ({what}) on {args.workers} "
        f"workers -> {out}",
        flush=True,
    )
    try:
        results = run_interruptible(evaluate(options))
    except Interrupted as exc:
        print(
            f"\n{exc}: the finished episodes are in {options.json_path}; run the same command "
            "with --resume to go on",
            flush=True,
        )
        return 130
    wall = time.monotonic() - started
    backend = next((r.vlm_backend for r in results if r.vlm_backend), "?")
    label = f"MOKA {args.mode}" + (f" ({args.ablation})" if args.ablation != "none" else "")
    if args.policy is not None:
        label = f"MOKA distilled ({args.policy.name})"
    label += f" [{backend}]"
    print("\nSuccess rate per task and subtask:\n")
    print(success_table(results, label))
    print("\nFailures:\n")
    print(failure_table(results))
    summary = runtime_summary(results)
    if args.policy is not None:
        print(f"\n{len(results)} episodes in {wall / 60:.1f} min wall")
    else:
        print(
            f"\nruntime's own work per subtask attempt: median "
            f"{summary['runtime_per_attempt_median_ms']:.0f} ms, p90 "
            f"{summary['runtime_per_attempt_p90_ms']:.0f} ms (VLM wait median "
            f"{summary['vlm_per_attempt_median_ms']:.0f} ms); {len(results)} episodes in "
            f"{wall / 60:.1f} min wall"
        )
    import cv2

    chart = out / "failures.png"
    cv2.imwrite(str(chart), cv2.cvtColor(failure_chart(results), cv2.COLOR_RGB2BGR))
    print(f"chart: {chart}\nresults: {options.json_path}")
    return 0 if results and all(not r.error for r in results) else 1
