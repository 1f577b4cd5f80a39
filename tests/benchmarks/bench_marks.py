"""Benchmark: the marks of one low-level query on a 640 x 480 image (two objects' masks given):
keypoints on both masks, label layout, grid and drawing. Target: under 15 ms.

Run: ``python tests/benchmarks/bench_marks.py [--runs 200]``
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from moka_rt.perception import TileGrid, draw_marks, propose_keypoints

W, H = 640, 480


def scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A table image with a broom (a thin handle and a head) and a glasses case (a ring)."""
    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal(170, 12, size=(H, W, 3)), 0, 255).astype(np.uint8)
    broom = np.zeros((H, W), dtype=np.uint8)
    cv2.line(broom, (90, 380), (330, 210), 1, 9)
    cv2.rectangle(broom, (300, 160), (380, 240), 1, -1)
    case = np.zeros((H, W), dtype=np.uint8)
    cv2.ellipse(case, (500, 320), (70, 45), 20, 0, 360, 1, -1)
    cv2.ellipse(case, (500, 320), (50, 28), 20, 0, 360, 0, -1)
    rgb[broom > 0] = (120, 80, 40)
    rgb[case > 0] = (40, 40, 60)
    return rgb, broom, case


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    args = parser.parse_args()
    rgb, broom, case = scene()
    grid = TileGrid(W, H)

    def once() -> None:
        grasped = ("broom", propose_keypoints(broom))
        unattached = ("glasses case", propose_keypoints(case))
        draw_marks(rgb, grasped, unattached, grid)

    for _ in range(10):
        once()
    wall, cpu = [], []
    for _ in range(args.runs):
        start, start_cpu = time.perf_counter(), time.thread_time()
        once()
        wall.append((time.perf_counter() - start) * 1e3)
        cpu.append((time.thread_time() - start_cpu) * 1e3)
    print(f"marks for 2 objects on {W}x{H} (keypoints + layout + grid + drawing), {args.runs} runs")
    # CPU time of this thread shows how much of a slow wall-clock run was waiting for a core.
    for name, times in (("wall", wall), ("thread CPU", cpu)):
        median, p99 = np.percentile(times, [50, 99])
        print(f"  {name}: median {median:.2f} ms, p99 {p99:.2f} ms (target < 15 ms)")


if __name__ == "__main__":
    main()
