"""Student policy speed on this machine: training steps per second for a few shapes and thread
counts, and the inference time of one control tick (chunk prediction + temporal ensembling).

    python tests/benchmarks/bench_policy.py [--steps 10] [--batch 48]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from moka_rt.policy.checkpoint import Checkpoint
from moka_rt.policy.data import DemonstrationSet
from moka_rt.policy.inference import PolicyRunner
from moka_rt.policy.model import PolicyConfig
from moka_rt.policy.train import TrainConfig, train_policy


def random_data(config: PolicyConfig, frames: int) -> DemonstrationSet:
    rng = np.random.default_rng(0)
    size, cameras = config.image_size, len(config.cameras)
    images = rng.integers(0, 255, (frames, cameras, 3, size, size), dtype=np.uint8)
    state = rng.normal(0, 1, (frames, config.state_dim)).astype(np.float32)
    action = rng.normal(0, 0.1, (frames, config.action_dim)).astype(np.float32)
    action[:, 6] = rng.choice([0.0, 0.08], frames)
    text = rng.normal(0, 1, (frames, config.text_dim)).astype(np.float32)
    episode = np.arange(frames) // 100
    return DemonstrationSet.from_arrays(images, state, text, action, episode=episode)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--batch", type=int, default=48)
    args = parser.parse_args()
    print(f"{'cameras':>8} {'threads':>7} {'ms/step':>8} {'steps/s':>8}")
    for cameras in (("top", "wrist"), ("top", "front", "wrist")):
        config = PolicyConfig(cameras=cameras)
        data = random_data(config, 400)
        for threads in (1, 2):
            train = TrainConfig(steps=args.steps, batch_size=args.batch, threads=threads)
            result = train_policy(data, config, train)
            per_step = result.seconds / args.steps
            print(f"{len(cameras):>8} {threads:>7} {per_step * 1e3:8.0f} {1 / per_step:8.2f}")
    runner = PolicyRunner(Checkpoint(result.model, config, data.normalization), threads=1)
    images = {c: np.zeros((240, 320, 3), np.uint8) for c in config.cameras}
    state = np.zeros(config.state_dim, np.float32)
    runner.act(images, state, "close the drawer")
    started = time.perf_counter()
    for _ in range(50):
        runner.act(images, state, "close the drawer")
    tick_ms = (time.perf_counter() - started) / 50 * 1e3
    print(
        f"inference (3 cameras 320x240 in, chunk {config.chunk}, 1 thread): {tick_ms:.1f} ms/tick"
    )


if __name__ == "__main__":
    main()
