"""Simulation speed: physics real-time factor per scene, and the top camera's frame time.

Run: python tests/benchmarks/bench_sim.py [--seconds 5] [--frames 30]
Prints, per task of the registry (or the empty table if there is none): the real-time factor of
bare physics (mj_step only), of physics with the arm controller (IK at 250 Hz, a pose command
every 0.2 s), then the top camera at 640x480: RGB + depth (one pass) + segmentation (second pass).
Single process; pin it to one core with taskset for a one-core figure.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from moka_rt.sim.poses import top_down_quat
from moka_rt.sim.world import SimWorld


def task_names() -> list[str | None]:
    try:
        from moka_rt.sim.tasks import TASKS
    except ImportError:
        return [None]
    return list(TASKS) or [None]


def physics_rtf(world: SimWorld, seconds: float) -> float:
    steps = round(seconds / world.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(world.model, world.data)
    return seconds / (time.perf_counter() - start)


def controlled_rtf(world: SimWorld, seconds: float) -> float:
    start = time.perf_counter()
    for tick in range(round(seconds / 0.2)):
        target = [0.5, 0.15 * np.sin(tick / 5), 0.55]
        world.set_pose_command(target, top_down_quat(0.0), 0.08, world.time)
        world.step(0.2)
    return seconds / (time.perf_counter() - start)


def frame_times(world: SimWorld, frames: int) -> list[float]:
    world.render_with_segmentation("top")  # warm up: context and buffers
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        world.render_with_segmentation("top")
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args()
    print(f"{'task':<20} {'physics RTF':>12} {'with control':>13} {'top RGB+D+seg ms':>18}")
    for name in task_names():
        world = SimWorld(name, seed=0)
        bare = physics_rtf(world, args.seconds)
        world.reset()
        controlled = controlled_rtf(world, args.seconds)
        world.reset()
        times = frame_times(world, args.frames)
        median = statistics.median(times) * 1000
        print(f"{name or 'empty_table':<20} {bare:>11.1f}x {controlled:>12.1f}x {median:>13.1f} ms")
        world.close()


if __name__ == "__main__":
    main()
