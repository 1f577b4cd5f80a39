"""Benchmark: antipodal grasp sampling for one object on a 640x480 depth image.

Renders a synthetic top-down scene (table plus one object), then times
``AntipodalGraspSampler.sample`` for 30 grasps, each run with a fresh seed, and prints the
median and p99 per object (target: median under 30 ms).

    python tests/benchmarks/bench_grasping.py [--runs 100]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from moka_rt.grasping import AntipodalConfig, AntipodalGraspSampler
from tests.test_grasping_scenes import (
    HEIGHT,
    WIDTH,
    Box,
    K,
    LyingCylinder,
    bounding_box,
    render,
    top_camera,
)

OBJECTS = {
    "box 10x4x5 cm": Box(0.5, 0.0, 0.05, 0.02, 0.05, yaw=0.3),
    "lying cylinder d4 cm": LyingCylinder(0.5, 0.05, 0.02, 0.1, yaw=1.0),
    "handle 30x2x2 cm": Box(0.45, -0.05, 0.15, 0.01, 0.02, yaw=-0.5),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    args = parser.parse_args()
    sampler = AntipodalGraspSampler(AntipodalConfig(num_grasps=30))
    T = top_camera(roll=0.0)
    print(f"depth image {WIDTH}x{HEIGHT}, {args.runs} runs per object, 30 grasps requested")
    for name, obj in OBJECTS.items():
        depth, label = render([obj], T)
        box = bounding_box(label, 1)
        sampler.sample(depth, K, T, box, rng=0)  # warm-up
        times, counts = [], []
        for run in range(args.runs):
            start = time.perf_counter()
            grasps = sampler.sample(depth, K, T, box, rng=run)
            times.append(time.perf_counter() - start)
            counts.append(len(grasps))
        ms = np.array(times) * 1000
        print(
            f"{name:22s} box {box[2] - box[0]}x{box[3] - box[1]} px: "
            f"median {np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms, "
            f"grasps {min(counts)}-{max(counts)}"
        )


if __name__ == "__main__":
    main()
