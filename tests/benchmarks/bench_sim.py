"""Simulation speed: physics real-time factor per scene, with and without the IK, and the top
camera's frame time.

Run: taskset -c 0 python tests/benchmarks/bench_sim.py [--seconds 5] [--frames 30]
         [--ik-hz 100 250] [--tasks table_wiping drawer_closing]
Prints, per task of the registry (or the empty table if there is none), real-time factors of:
bare physics (``mj_step`` only, the scene at rest); ``SimWorld.step`` with the arm tracking a
pose command sent every 0.2 s (the controller's 5 Hz) through the differential IK at each
``--ik-hz`` rate; the task's scripted solution of its first subtask at the first ``--ik-hz``
rate (the arm touching, pushing and carrying objects). Then the median time of the top camera
at 640x480: RGB + depth (one pass) + segmentation (second pass). No rendering happens during
the RTF runs. Each RTF is given twice: against wall time and against the process's CPU time.
On a shared machine the wall figure includes time the core spent on other processes; the CPU
figure is what one core of our own costs. Single process; pin it to one core with taskset for
a one-core figure.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
from collections.abc import Callable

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


def timed_rtf(run: Callable[[], None], seconds: float) -> tuple[float, float]:
    """Simulated ``seconds`` over the wall and CPU time ``run`` took."""
    wall, cpu = time.perf_counter(), time.process_time()
    run()
    return seconds / (time.perf_counter() - wall), seconds / (time.process_time() - cpu)


def physics_rtf(world: SimWorld, seconds: float) -> tuple[float, float]:
    steps = round(seconds / world.timestep)
    return timed_rtf(lambda: mujoco.mj_step(world.model, world.data, steps), seconds)


def controlled_rtf(world: SimWorld, seconds: float) -> tuple[float, float]:
    def run() -> None:
        for tick in range(round(seconds / 0.2)):
            target = [0.5, 0.15 * np.sin(tick / 5), 0.55]
            world.set_pose_command(target, top_down_quat(0.0), 0.08, world.time)
            world.step(0.2)

    return timed_rtf(run, seconds)


def scripted_rtf(world: SimWorld) -> tuple[float, float]:
    """RTF of driving the first subtask's scripted solution (sim time over wall / CPU time)."""
    start_sim = world.time
    wall, cpu = time.perf_counter(), time.process_time()
    world.run_scripted(world.scripted_solution(0))
    seconds = world.time - start_sim
    return seconds / (time.perf_counter() - wall), seconds / (time.process_time() - cpu)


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
    parser.add_argument("--ik-hz", type=float, nargs="+", default=[100.0, 250.0])
    parser.add_argument("--tasks", nargs="+", default=None, help="default: every task")
    args = parser.parse_args()
    # A scripted push that stops short of its last waypoint is expected, not news here.
    logging.getLogger("moka_rt.sim.scripted").setLevel(logging.ERROR)
    columns = ["bare physics"] + [f"with IK {hz:g} Hz" for hz in args.ik_hz] + ["scripted"]
    print("RTF as wall / CPU time; camera: top RGB + depth + segmentation, median")
    print(f"{'task':<20}" + "".join(f"{c:>20}" for c in columns) + f"{'camera ms':>11}")
    for name in args.tasks or task_names():
        world = SimWorld(name, seed=0)
        figures = [physics_rtf(world, args.seconds)]
        world.close()
        for hz in args.ik_hz:
            world = SimWorld(name, seed=0, ik_hz=hz)
            figures.append(controlled_rtf(world, args.seconds))
            world.close()
        if name is not None:
            world = SimWorld(name, seed=0, ik_hz=args.ik_hz[0])
            figures.append(scripted_rtf(world))
            world.close()
        world = SimWorld(name, seed=0)
        median = statistics.median(frame_times(world, args.frames)) * 1000
        world.close()
        cells = "".join(f"{f'{wall:.1f}x / {cpu:.1f}x':>20}" for wall, cpu in figures)
        print(f"{name or 'empty_table':<20}{cells}{median:>11.1f}", flush=True)


if __name__ == "__main__":
    main()
