"""Dataset and student figures: bytes per episode, write and read speed, and training speed.

Renders real simulated frames (the drawer-closing scene, ``top``/``front``/``wrist``, with the
arm moving), writes ``--episodes`` episodes of ``--frames`` frames (5 Hz, 320 x 240 h264) into
a LeRobot dataset, reads them back, then trains the default student for ``--train-steps``
steps on 1 thread. Rendering is timed apart from writing.

    python tests/benchmarks/bench_dataset.py [--episodes 3] [--frames 50] [--train-steps 200]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import moka_rt.sim  # noqa: F401  (headless rendering before mujoco loads)
from moka_rt.dataset import DatasetReader, DatasetSpec, DatasetWriter, state_vector
from moka_rt.sim.world import SimWorld

CAMERAS = ("top", "front", "wrist")


def render_episode(world: SimWorld, frames: int, seed: int) -> list[tuple[dict, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(frames):
        linear = rng.uniform(-0.05, 0.05, 3)
        world.set_twist_command(linear, np.zeros(3), 0.08, world.time)
        world.step(0.2)
        images = {c: world.render(c).rgb for c in CAMERAS}
        s = world.robot_state()
        state = state_vector(s.ee_pos, s.ee_quat, s.gripper_width, s.q)
        out.append((images, state, np.r_[linear, np.zeros(3), 0.08].astype(np.float32)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--train-steps", type=int, default=200)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-dataset-")) / "ds"
    world = SimWorld("drawer_closing", 0, render_size=(320, 240))
    try:
        started = time.perf_counter()
        episodes = [render_episode(world, args.frames, e) for e in range(args.episodes)]
        render_s = time.perf_counter() - started
        spec = DatasetSpec(cameras=CAMERAS, width=320, height=240)
        write_s = 0.0
        with DatasetWriter(root, spec) as writer:
            for e, frames in enumerate(episodes):
                started = time.perf_counter()
                buffer = writer.begin_episode(
                    "close the drawer", task_name="drawer_closing", seed=e
                )
                for images, state, action in frames:
                    buffer.add_frame(images, state, action)
                buffer.finish(True)
                write_s += time.perf_counter() - started
        total = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
        videos = sum(p.stat().st_size for p in (root / "videos").rglob("*.mp4"))
        n = args.episodes * args.frames
        started = time.perf_counter()
        reader = DatasetReader(root)
        for i in range(len(reader)):
            reader.episode(i)
        read_s = time.perf_counter() - started
        raw = n * len(CAMERAS) * 320 * 240 * 3
        print(f"episodes {args.episodes} x {args.frames} frames, 3 cameras 320x240, 5 Hz, h264")
        print(f"  rendering (not counted)  {render_s / n * 1e3:7.1f} ms/frame (3 cameras)")
        print(
            f"  write                    {write_s / n * 1e3:7.1f} ms/frame"
            f"  ({n / write_s:.0f} frames/s)"
        )
        print(f"  read back (decode)       {read_s / n * 1e3:7.1f} ms/frame")
        print(
            f"  size                     {total / args.episodes / 1e6:7.2f} MB/episode, "
            f"{total / n / 1e3:.1f} kB/frame (videos {videos / total:.0%}); "
            f"raw RGB would be {raw / total:.0f}x larger"
        )
        if args.train_steps:
            bench_training(root, args.train_steps)
    finally:
        world.close()
        shutil.rmtree(root.parent, ignore_errors=True)


def bench_training(root: Path, steps: int) -> None:
    from moka_rt.policy.data import DemonstrationSet
    from moka_rt.policy.model import PolicyConfig
    from moka_rt.policy.train import TrainConfig, train_policy

    config = PolicyConfig(cameras=CAMERAS)
    started = time.perf_counter()
    data = DemonstrationSet.from_dataset(root, config)
    load_s = time.perf_counter() - started
    result = train_policy(data, config, TrainConfig(steps=steps, batch_size=64, threads=1))
    s = result.summary()
    print(
        f"student (3 cameras 64x64, batch 64, 1 thread): load {load_s:.1f} s for {len(data)} "
        f"frames; {steps} steps in {s['seconds']:.1f} s = {s['seconds'] / steps * 1e3:.0f} "
        f"ms/step; loss {s['first_loss']:.3f} -> {s['final_loss']:.3f}"
    )


if __name__ == "__main__":
    main()
