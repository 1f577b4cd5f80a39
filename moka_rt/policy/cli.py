"""``moka-rt train --dataset DIR --out CKPT [--steps N] [--batch B] [--chunk K]``: distil a
student policy from a demonstration dataset, printing progress, and write the checkpoint (with
the longest demonstration of each subtask, for evaluation time limits) and its loss plot
(``CKPT`` with the suffix ``.loss.png``). ``--only-durations`` writes the durations into an
existing checkpoint without training."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from moka_rt.policy.errors import PolicyError


def register_train(p: argparse.ArgumentParser) -> None:
    """Add ``train``'s arguments to its subparser."""
    p.add_argument("--dataset", required=True, type=Path, help="LeRobot dataset folder")
    p.add_argument("--out", required=True, type=Path, help="checkpoint file to write (.pt)")
    p.add_argument("--steps", type=int, default=2000, help="training steps (default 2000)")
    p.add_argument("--batch", type=int, default=64, help="batch size (default 64)")
    p.add_argument("--lr", type=float, default=1e-3, help="learning rate (default 1e-3)")
    p.add_argument("--image-size", type=int, default=64, help="image side in pixels (64)")
    p.add_argument("--chunk", type=int, default=8, help="actions predicted per step (8)")
    p.add_argument("--keypoints", type=int, default=32, help="keypoints per camera (32)")
    p.add_argument("--shift", type=int, default=4, help="random image shift, pixels (4)")
    p.add_argument(
        "--cameras", default="", help="comma-separated cameras (default: all of the dataset)"
    )
    p.add_argument(
        "--keep-idle",
        action="store_true",
        help="train on the frames where the demonstration waits too (default: left out)",
    )
    p.add_argument(
        "--minutes", type=float, default=0.0, help="stop after this much training time (0: none)"
    )
    p.add_argument(
        "--threads", type=int, default=1, help="torch CPU threads (default 1: see TrainConfig)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--only-durations",
        action="store_true",
        help="do not train: write the dataset's longest demonstration of each subtask into the "
        "existing checkpoint --out (for checkpoints trained before they were kept)",
    )
    p.set_defaults(func=train_main)


class _ProgressLine:
    """A one-line progress bar on stderr, redrawn at most 10 times a second."""

    def __init__(self) -> None:
        self.started = time.perf_counter()
        self._shown = 0.0

    def __call__(self, step: int, steps: int, loss: float) -> None:
        now = time.perf_counter()
        if step != steps and now - self._shown < 0.1:
            return
        self._shown = now
        done = int(30 * step / steps)
        rate = step / max(now - self.started, 1e-9)
        sys.stderr.write(
            f"\rtrain [{'#' * done}{'.' * (30 - done)}] {step}/{steps} "
            f"loss {loss:.4f} {rate:.1f} steps/s"
        )
        if step == steps:
            sys.stderr.write("\n")
        sys.stderr.flush()


def loss_plot_path(checkpoint: Path) -> Path:
    return checkpoint.with_suffix(".loss.png")


def train_main(args: argparse.Namespace) -> int:
    """Run ``moka-rt train``; returns the exit code."""
    try:
        import torch  # noqa: F401
    except ImportError:
        print("moka-rt train: needs torch: pip install 'moka-rt[policy,dataset]'", file=sys.stderr)
        return 2
    from moka_rt.dataset import DatasetError, DatasetReader
    from moka_rt.policy.checkpoint import save_checkpoint
    from moka_rt.policy.data import DemonstrationSet
    from moka_rt.policy.demonstrations import dataset_durations
    from moka_rt.policy.model import PolicyConfig
    from moka_rt.policy.plot import draw_loss_plot
    from moka_rt.policy.train import TrainConfig, train_policy

    if args.only_durations:
        return _write_durations(args.dataset, args.out)
    try:
        reader = DatasetReader(args.dataset)
        durations = dataset_durations(args.dataset)
        cameras = tuple(c for c in args.cameras.split(",") if c) or reader.cameras
        policy_config = PolicyConfig(
            cameras=cameras,
            image_size=args.image_size,
            image_features=args.keypoints,
            chunk=args.chunk,
            state_dim=len(reader.spec.state_names),
            action_dim=len(reader.spec.action_names),
        )
        started = time.perf_counter()
        data = DemonstrationSet.from_dataset(
            args.dataset, policy_config, drop_idle=not args.keep_idle
        )
        recorded = sum(e.length for e in reader.episodes)
        print(
            f"dataset {args.dataset}: {data.episodes} episodes, {recorded} frames "
            f"({len(data)} trained on, idle ones left out: {not args.keep_idle}), cameras "
            f"{', '.join(cameras)} (loaded in {time.perf_counter() - started:.1f} s)"
        )
        config = TrainConfig(
            steps=args.steps,
            batch_size=args.batch,
            learning_rate=args.lr,
            shift=args.shift,
            max_seconds=args.minutes * 60,
            seed=args.seed,
            threads=args.threads,
        )
        result = train_policy(data, policy_config, config, progress=_ProgressLine())
        if len(result.losses) < config.steps:
            sys.stderr.write(f"\nstopped at the time limit of {args.minutes:g} min\n")
    except (DatasetError, PolicyError, ValueError) as exc:
        print(f"moka-rt train: {exc}", file=sys.stderr)
        return 1
    summary = result.summary()
    training = {
        **summary,
        "dataset": str(args.dataset),
        "episodes": data.episodes,
        "frames": len(data),
        "recorded_frames": recorded,
        "batch_size": config.batch_size,
        "learning_rate": config.learning_rate,
        "threads": config.threads,
        "chunk": policy_config.chunk,
        "shift": config.shift,
    }
    save_checkpoint(args.out, result.model, data.normalization, training, durations)
    plot = draw_loss_plot(result.losses, loss_plot_path(args.out), title=f"{args.out.name} loss")
    print(
        f"trained {summary['steps']} steps in {summary['seconds']:.1f} s "
        f"({summary['steps_per_s']:.2f} steps/s): loss "
        f"{summary['first_loss']:.4f} -> {summary['final_loss']:.4f}; wrote {args.out} and {plot}"
    )
    return 0


def _write_durations(dataset: Path, checkpoint: Path) -> int:
    from moka_rt.dataset import DatasetError
    from moka_rt.policy.checkpoint import set_demonstrated
    from moka_rt.policy.demonstrations import dataset_durations

    try:
        durations = dataset_durations(dataset)
        set_demonstrated(checkpoint, durations)
    except (DatasetError, PolicyError) as exc:
        print(f"moka-rt train: {exc}", file=sys.stderr)
        return 1
    for instruction, seconds in durations.longest_s.items():
        print(f"{instruction!r}: longest demonstration per subtask {list(seconds)} s")
    print(f"wrote the demonstrated durations of {dataset} into {checkpoint}")
    return 0
