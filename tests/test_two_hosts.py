"""Two hosts in network namespaces made by the test: ``configs/examples/two_hosts.toml`` with
the router, sim, controller and orchestrator on host A and ``reasoning`` and ``perception``
attached from host B over a veth link; an episode across the link, then the link cut and
restored in the middle of one."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tests.kernel_harness import REPO, child_env
from tests.netns import Host, two_hosts

CONFIG = "configs/examples/two_hosts.toml"
PORT = 7447
"""Free by construction: nothing else listens in a namespace the test has just made."""
REMOTE_GROUPS = ("reasoning", "perception")
LEASE_S = 1.0
CUT_S = 3.0
"""Longer than the lease, so the router drops host B's sessions."""
EPISODE_TIMEOUT_S = 75.0
WATCHDOG_S = 0.5
"""The sim's ``watchdog_s``: a command older than this makes it hold the arm."""
STOP_S = 0.5
"""Time the held arm may take to come to a stop (it decelerates at the joint limits)."""
STILL_RAD_S = 0.05
"""Fastest joint speed that still counts as holding still (the controller's own "settled")."""
RUN_OVERRIDES = ("orchestrator.video_hz=0",)
"""No episode video: its frames render on the sim's physics thread, and on a busy 2-core
machine a render can stall the robot state beyond the controller's 0.5 s limit."""


def read_lines(path: Path) -> list[dict[str, Any]]:
    """The complete JSON lines of a ``moka-rt echo`` log (a line being written is skipped)."""
    rows = []
    for line in path.read_text().splitlines():
        if line.startswith("{"):
            try:
                rows.append(json.loads(line)["msg"])
            except json.JSONDecodeError:
                continue
    return rows


class Deployment:
    """The example on two hosts: ``moka-rt run`` on A, one ``moka-rt attach`` per remote group
    on B, and ``moka-rt echo`` of the events and the robot state on A."""

    def __init__(
        self,
        a: Host,
        b: Host,
        folder: Path,
        remote_groups: tuple[str, ...] = REMOTE_GROUPS,
        overrides: tuple[str, ...] = (),
    ) -> None:
        self.a, self.b, self.folder = a, b, folder
        self.remote_groups = remote_groups
        self.overrides = RUN_OVERRIDES + overrides
        self.endpoint = f"tcp/{a.address}:{PORT}"
        self.env = child_env()
        self.attached: dict[str, subprocess.Popen[str]] = {}
        self.watchers: list[subprocess.Popen[str]] = []
        self.runs = 0

    def cli(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "moka_rt.cli", *args]

    def log(self, name: str) -> Path:
        return self.folder / f"{name}.log"

    def start_run(self) -> subprocess.Popen[str]:
        """``moka-rt run`` on A (router, sim, controller, orchestrator) on A's link address,
        then the watchers once its router listens."""
        self.runs += 1
        self.run_name = f"run{self.runs}"
        self.run = self.a.start(
            self.cli(
                "run",
                CONFIG,
                "--set",
                f'runtime.listen=["{self.endpoint}"]',
                "--set",
                f'orchestrator.output_dir="{self.folder / "episodes"}"',
                *(arg for override in self.overrides for arg in ("--set", override)),
            ),
            cwd=REPO,
            env=self.env,
            log=self.log(self.run_name),
        )
        self.wait_for(lambda: "router listening" in self.run_log(), 30, "the router on host A")
        for key, name in (("events/**", "events"), ("robot/state", "states")):
            watcher = self.a.start(
                self.cli("echo", key, "--connect", self.endpoint),
                cwd=REPO,
                env=self.env,
                log=self.log(f"{self.run_name}-{name}"),
            )
            self.watchers.append(watcher)
        return self.run

    def attach_remote_groups(self) -> None:
        for group in self.remote_groups:
            self.attached[group] = self.b.start(
                self.cli(
                    "attach",
                    CONFIG,
                    "--group",
                    group,
                    "--connect",
                    self.endpoint,
                    *(arg for override in self.overrides for arg in ("--set", override)),
                ),
                cwd=REPO,
                env=self.env,
                log=self.log(f"attach-{group}"),
            )

    def run_log(self) -> str:
        return self.log(self.run_name).read_text()

    def events(self) -> list[dict[str, Any]]:
        return read_lines(self.log(f"{self.run_name}-events"))

    def states(self) -> list[dict[str, Any]]:
        return read_lines(self.log(f"{self.run_name}-states"))

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if self.run.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{what}: not seen within {timeout:.0f} s\n{self.tail()}")

    def wait_run(self) -> int:
        try:
            return self.run.wait(timeout=EPISODE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"moka-rt run still running after {EPISODE_TIMEOUT_S:.0f} s\n{self.tail()}"
            ) from None

    def stop_watchers(self) -> None:
        for watcher in self.watchers:
            # Observers only: SIGTERM ends them at once; every line they printed is flushed.
            watcher.send_signal(signal.SIGTERM)
            watcher.wait(timeout=10)
        self.watchers.clear()

    def stop_remote_groups(self) -> dict[str, int]:
        """SIGTERM (Ctrl-C's twin) to each attached group; their exit codes."""
        for proc in self.attached.values():
            proc.send_signal(signal.SIGTERM)
        return {group: proc.wait(timeout=15) for group, proc in self.attached.items()}

    def tail(self, lines: int = 40) -> str:
        parts = []
        for path in sorted(self.folder.glob("*.log")):
            if "events" in path.name or "states" in path.name:
                continue
            text = "\n".join(path.read_text().splitlines()[-lines:])
            parts.append(f"--- {path.name}\n{text}")
        return "\n".join(parts)


def episode_seconds(run_log: str) -> float:
    """The orchestrator's own figure: ``SUCCESS: drawer_closing seed 0 (13.4 s)``."""
    line = next(x for x in run_log.splitlines() if "SUCCESS:" in x or "FAILURE:" in x)
    return float(line.rpartition("(")[2].split()[0])


def assert_everything_ended(dep: Deployment) -> None:
    codes = dep.stop_remote_groups()
    assert codes == dict.fromkeys(dep.remote_groups, 0), f"attached groups exited {codes}"
    dep.stop_watchers()
    assert dep.a.pids() == [], f"left on host A: {dep.a.pids()}"
    assert dep.b.pids() == [], f"left on host B: {dep.b.pids()}"


def test_an_episode_completes_with_reasoning_and_perception_on_another_host(tmp_path):
    with two_hosts() as (a, b):
        dep = Deployment(a, b, tmp_path)
        dep.attach_remote_groups()
        dep.start_run()
        code = dep.wait_run()
        log = dep.run_log()
        assert code == 0, dep.tail()
        assert "SUCCESS: drawer_closing seed 0" in log
        for group in REMOTE_GROUPS:
            assert f"waiting for remote group {group!r}" in log
        # The remote actors ran on host B: their processes were attached there, not started on A.
        assert "VLM backend oracle" in dep.log("attach-reasoning").read_text()
        records = list((tmp_path / "episodes").glob("*/episode.json"))
        assert len(records) == 1 and json.loads(records[0].read_text())["success"] is True
        assert_everything_ended(dep)


def test_a_cut_link_holds_the_arm_then_the_remote_groups_serve_again(tmp_path):
    with two_hosts() as (a, b):
        dep = Deployment(a, b, tmp_path)
        dep.attach_remote_groups()
        dep.start_run()
        # Cut while the orchestrator waits on host B (marks, then the motion query): the arm
        # is at rest at the neutral pose and its controller is on host A.
        dep.wait_for(
            lambda: any(
                e["kind"] == "stage" and e["message"].startswith("subtask 1: marks")
                for e in dep.events()
            ),
            EPISODE_TIMEOUT_S,
            "the marks stage of subtask 1",
        )
        cut_ns = time.time_ns()
        b.link_down()
        time.sleep(CUT_S)
        restored_ns = time.time_ns()
        b.link_up()
        code = dep.wait_run()
        log = dep.run_log()

        # The episode resumed after the restore, or failed at once with the reason.
        if code == 0:
            assert "SUCCESS: drawer_closing seed 0" in log, dep.tail()
        else:
            assert code == 1, dep.tail()
            assert "FAILURE: drawer_closing seed 0" in log, dep.tail()
            outcomes = [e for e in dep.events() if e["kind"] == "attempt"]
            assert outcomes, dep.tail()
            first = outcomes[0]
            assert "perception" in first["message"] or "reasoning" in first["message"]
            detected_s = (first["stamp_ns"] - cut_ns) / 1e9
            assert 0 < detected_s < LEASE_S + 2.5, f"failure {detected_s:.2f} s after the cut"

        # The arm held still while the link was cut (as long as the sim ran).
        cut = [s for s in dep.states() if cut_ns <= s["stamp_ns"] <= restored_ns]
        assert len(cut) >= 10, f"{len(cut)} robot states during the cut"
        fastest = max(max(abs(v) for v in s["joint_velocities"]) for s in cut)
        assert fastest < STILL_RAD_S, f"joints moved at {fastest:.3f} rad/s during the cut"

        # Host B's groups outlived the cut, reconnect by themselves and serve the next episode.
        assert all(proc.poll() is None for proc in dep.attached.values()), dep.tail()
        dep.stop_watchers()
        dep.start_run()
        code = dep.wait_run()
        assert code == 0, dep.tail()
        assert "SUCCESS: drawer_closing seed 0" in dep.run_log()
        assert_everything_ended(dep)


def test_with_the_controller_across_a_cut_link_the_sim_watchdog_holds_the_arm(tmp_path):
    with two_hosts() as (a, b):
        dep = Deployment(
            a,
            b,
            tmp_path,
            remote_groups=(*REMOTE_GROUPS, "control"),
            overrides=("groups.control.remote=true",),
        )
        dep.attach_remote_groups()
        dep.start_run()
        dep.wait_for(
            lambda: any(
                e["kind"] == "stage" and e["message"].startswith("subtask 1: executing")
                for e in dep.events()
            ),
            EPISODE_TIMEOUT_S,
            "the execution of subtask 1",
        )
        # Let the motion get going, then cut the commands off mid-motion.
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
        log = dep.run_log()
        assert code in (0, 1), dep.tail()
        assert ("SUCCESS:" if code == 0 else "FAILURE:") + " drawer_closing seed 0" in log

        states = [s for s in dep.states() if s["stamp_ns"] >= cut_ns]
        held = next((s for s in states if s.get("holding")), None)
        assert held is not None, f"the sim never held the arm after the cut\n{dep.tail()}"
        hold_s = (held["stamp_ns"] - cut_ns) / 1e9
        assert hold_s < WATCHDOG_S + 0.3, f"the watchdog held the arm {hold_s:.2f} s after the cut"
        # A controlled stop, then still, for the rest of the cut.
        settled = [
            s for s in states if held["stamp_ns"] + STOP_S * 1e9 <= s["stamp_ns"] <= restored_ns
        ]
        assert settled, "no robot state during the cut after the stop"
        assert all(s.get("holding") for s in settled)
        fastest = max(max(abs(v) for v in s["joint_velocities"]) for s in settled)
        assert fastest < STILL_RAD_S, f"joints moved at {fastest:.3f} rad/s while held"
        assert_everything_ended(dep)
