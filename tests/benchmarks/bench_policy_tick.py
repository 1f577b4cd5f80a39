"""The work of one control tick of a policy episode, in one process (no transport): stepping
the world one 200 ms period, rendering the student's cameras at a few sizes, the student's
inference, the sim's success check. A student (untrained, with the distilled student's shapes)
or a checkpoint given with ``--checkpoint``.

    python tests/benchmarks/bench_policy_tick.py [--checkpoint CKPT] [--task drawer_closing]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from moka_rt.dataset.features import state_vector
from moka_rt.policy.checkpoint import Checkpoint
from moka_rt.policy.data import Normalization
from moka_rt.policy.inference import PolicyRunner
from moka_rt.policy.model import PolicyConfig, StudentPolicy
from moka_rt.sim.world import SimWorld

SIZES = ((640, 480), (320, 240), (160, 120))


def per_call_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()
    started = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - started) / repeats * 1e3


def student(checkpoint: str) -> PolicyRunner:
    if checkpoint:
        return PolicyRunner.load(checkpoint)
    config = PolicyConfig(cameras=("top", "wrist"))
    model = StudentPolicy(config).eval()
    rng = np.random.default_rng(0)
    norm = Normalization.fit(rng.normal(size=(10, 15)), rng.normal(size=(10, 7)))
    return PolicyRunner(Checkpoint(model, config, norm))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="")
    parser.add_argument("--task", default="drawer_closing")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    runner = student(args.checkpoint)
    world = SimWorld(args.task, 0)
    cameras = runner.cameras
    print(f"task {args.task}, cameras {', '.join(cameras)}, {args.repeats} repeats")

    def moving_period() -> None:
        # A fresh twist command every period, as the policy sends: the IK runs at every tick.
        world.set_twist_command(np.array([0.02, 0, 0]), np.zeros(3), 0.08, world.time)
        world.step(0.2)

    print(f"step one 200 ms period, arm moving: {per_call_ms(moving_period, args.repeats):6.1f} ms")
    for width, height in SIZES:
        ms = per_call_ms(
            lambda w=width, h=height: [world.render(c, w, h) for c in cameras], args.repeats
        )
        print(f"render {len(cameras)} cameras at {width}x{height}: {ms:6.1f} ms")
    images = {c: world.render(c, 320, 240).rgb for c in cameras}
    s = world.robot_state()
    state = state_vector(s.ee_pos, s.ee_quat, s.gripper_width, s.q)
    ms = per_call_ms(lambda: runner.act(images, state, world.task.instruction), args.repeats)
    print(f"student inference (1 thread): {ms:6.1f} ms")
    print(f"success check: {per_call_ms(lambda: world.check(0), args.repeats):6.2f} ms")
    world.close()


if __name__ == "__main__":
    main()
