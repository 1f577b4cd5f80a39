"""``moka-rt tasks`` and ``moka-rt scene``: what the simulated tasks are and look like."""

from __future__ import annotations

import argparse
from pathlib import Path


def register_tasks(p: argparse.ArgumentParser) -> None:
    p.set_defaults(func=tasks_main)


def tasks_main(_args: argparse.Namespace) -> int:
    from moka_rt.sim.tasks import TASKS

    for name, cls in TASKS.items():
        print(f"{name}: {cls.instruction}")
        for i, sub in enumerate(cls.subtasks, 1):
            objects = ", ".join(
                f"{k}={v}"
                for k, v in (("grasped", sub.object_grasped), ("unattached", sub.object_unattached))
                if v
            )
            print(f"  {i}. {sub.instruction}  [{objects}]")
    return 0


def register_scene(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", help="a task name (see `moka-rt tasks`), or `all` for an overview")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="PNG to write (default <task>-seed<N>.png)")
    p.set_defaults(func=scene_main)


def scene_main(args: argparse.Namespace) -> int:
    import cv2

    from moka_rt.runtime.errors import ConfigError
    from moka_rt.sim.scene_picture import overview_grid, render_scene_picture
    from moka_rt.sim.tasks import TASKS

    if args.task != "all" and args.task not in TASKS:
        raise ConfigError(f"unknown task {args.task!r}; tasks: {', '.join(TASKS)}")
    if args.task == "all":
        picture = overview_grid([render_scene_picture(name, args.seed) for name in TASKS])
    else:
        picture = render_scene_picture(args.task, args.seed)
    out = args.out or Path(f"{args.task}-seed{args.seed}.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    print(f"wrote {out} ({picture.shape[1]}x{picture.shape[0]})")
    return 0
