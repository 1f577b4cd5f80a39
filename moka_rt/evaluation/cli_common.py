"""What the ``eval`` and ``collect`` subcommands share: worker options and the task list."""

from __future__ import annotations

import argparse

from moka_rt.runtime.errors import ConfigError


def add_worker_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--episode-timeout`` and the repeatable ``--set KEY=VALUE``."""
    p.add_argument("--workers", type=int, default=2, help="parallel worker runtimes")
    p.add_argument("--episode-timeout", type=float, default=600.0)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override for every worker (repeatable)",
    )


def parse_tasks(text: str) -> list[str]:
    """``all`` or a comma list of task names, checked against the known tasks."""
    from moka_rt.sim.tasks import TASKS

    tasks = list(TASKS) if text == "all" else [t.strip() for t in text.split(",")]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise ConfigError(
            f"--tasks: unknown task(s) {', '.join(unknown)}; tasks: {', '.join(TASKS)}"
        )
    return tasks
