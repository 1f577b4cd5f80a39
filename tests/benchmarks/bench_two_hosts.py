"""Figures of ``configs/examples/two_hosts.toml`` in two network namespaces (needs root).

Episode wall time with ``reasoning`` and ``perception`` attached from host B over a veth link
against the same config with everything on host A (the groups attached from A itself); then
one link cut of 3 s during the marks stage (detection time, arm speed during the cut) and one
with the controller on B too, cut mid-motion (time until the sim's watchdog holds the arm).

    python tests/benchmarks/bench_two_hosts.py [--episodes 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.netns import two_hosts  # noqa: E402
from tests.test_two_hosts import CUT_S, REMOTE_GROUPS, Deployment, episode_seconds  # noqa: E402


def one_episode(folder: Path, *, across: bool) -> tuple[int, float, float]:
    """Exit code, the orchestrator's episode time and the whole ``run`` wall time."""
    folder.mkdir(parents=True)
    with two_hosts() as (a, b):
        dep = Deployment(a, b if across else a, folder)
        dep.attach_remote_groups()
        started = time.monotonic()
        dep.start_run()
        code = dep.wait_run()
        wall = time.monotonic() - started
        dep.stop_remote_groups()
        dep.stop_watchers()
        return code, episode_seconds(dep.run_log()), wall


def cut_during(folder: Path, *, stage: str, controller_remote: bool) -> dict[str, float | str]:
    groups = (*REMOTE_GROUPS, "control") if controller_remote else REMOTE_GROUPS
    overrides = ("groups.control.remote=true",) if controller_remote else ()
    folder.mkdir(parents=True)
    with two_hosts() as (a, b):
        dep = Deployment(a, b, folder, remote_groups=groups, overrides=overrides)
        dep.attach_remote_groups()
        dep.start_run()
        dep.wait_for(
            lambda: any(e["kind"] == "stage" and stage in e["message"] for e in dep.events()),
            75,
            stage,
        )
        if controller_remote:
            dep.wait_for(
                lambda: any(max(map(abs, s["joint_velocities"])) > 0.05 for s in dep.states()[-5:]),
                10,
                "the arm moving",
            )
        cut_ns = time.time_ns()
        b.link_down()
        time.sleep(CUT_S)
        restored_ns = time.time_ns()
        b.link_up()
        code = dep.wait_run()
        outcomes = [e for e in dep.events() if e["kind"] == "attempt"]
        after = [s for s in dep.states() if s["stamp_ns"] >= cut_ns]
        held = next((s for s in after if s.get("holding")), None)
        during = [s for s in after if s["stamp_ns"] <= restored_ns]
        figures: dict[str, float | str] = {"exit": code}
        if outcomes:
            figures["first failure after cut s"] = (outcomes[0]["stamp_ns"] - cut_ns) / 1e9
            figures["reason"] = outcomes[0]["message"]
        if held is not None:
            figures["watchdog hold after cut s"] = (held["stamp_ns"] - cut_ns) / 1e9
        if during:
            figures["max joint speed in cut rad/s"] = max(
                max(abs(v) for v in s["joint_velocities"]) for s in during
            )
        dep.stop_remote_groups()
        dep.stop_watchers()
        return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_two_hosts-"))
    print(f"load average {os.getloadavg()[0]:.1f}, logs in {root}")
    for across in (False, True):
        name = "two hosts" if across else "one host"
        for i in range(args.episodes):
            folder = root / f"{name.replace(' ', '_')}{i}"
            code, episode_s, wall_s = one_episode(folder, across=across)
            print(
                f"{name}, episode {i}: exit {code}, episode {episode_s:.1f} s, run {wall_s:.1f} s"
            )
    cases = (("subtask 1: marks", False), ("subtask 1: executing", True))
    for stage, controller_remote in cases:
        figures = cut_during(
            root / f"cut-{stage.split()[-1]}", stage=stage, controller_remote=controller_remote
        )
        where = "controller on B too" if controller_remote else "reasoning+perception on B"
        print(f"cut {CUT_S:.0f} s at {stage!r} ({where}):")
        for key, value in figures.items():
            print(f"  {key}: {value:.3f}" if isinstance(value, float) else f"  {key}: {value}")


if __name__ == "__main__":
    main()
