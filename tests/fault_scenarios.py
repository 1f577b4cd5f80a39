"""Fault scenarios on a watched MOKA runtime (tests/fault_harness.py): each runs one episode
with one fault and returns a :class:`FaultReport` whose ``problems`` list every defined
behaviour that was not seen (empty: the fault was survived). Shared by tests/test_faults.py
and tests/benchmarks/bench_faults.py.
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from moka_rt.episode.record import EpisodeRecord, load_episode
from tests.fault_harness import TickStats, Watch, frozen
from tests.test_reasoning_backends import Reply, ScriptedServer, ok_body

PERIOD_S = 0.2
"""The controller's period (5 Hz)."""
WATCHDOG_S = 0.5
"""The sim's command watchdog (``sim.watchdog_s``)."""
SIM_LAG_S = 0.1
"""How far the realtime sim may fall behind the wall clock on a loaded machine (it drops
physics time to catch up, which delays its watchdog in wall time)."""
AT_REST = 0.05
"""rad/s: a joint slower than this is at rest."""
THINK_S = 1.5
"""The oracle answers after this long in the process-fault runs, so that a query is surely
running when the fault comes."""
PROCESS_FAULT_SETS = ("orchestrator.run_on_start=false", f"reasoning.vlm.added_latency_s={THINK_S}")
"""Episodes on request (the orchestrator's ``episode`` goal), the oracle thinking THINK_S."""
REFUSED_RETRIES = (
    "reasoning.vlm.max_retries=4",
    "reasoning.vlm.backoff_base_s=0.5",
    "reasoning.vlm.backoff_max_s=1.0",
)
"""The refused endpoint: four retries (2-3.5 s of backoff), so the controller's figures cover
the fault before the job's runtime stops."""


@dataclass
class FaultReport:
    """One injected fault and what followed."""

    fault: str
    detected_s: float | None = None
    """Injection -> first notice (token gone for SIGKILL/SIGSTOP, the sim holding the arm for
    the controller gone, the episode's end for the VLM faults)."""
    supervisor_s: float | None = None
    """SIGKILL: injection -> the launcher's 'died' line."""
    recovered_s: float | None = None
    """Injection -> the actor's token back."""
    still_s: float | None = None
    """Controller gone: injection -> every joint at rest."""
    command_age_s: float | None = None
    """Controller gone: age of the newest command when the sim held the arm."""
    ticks: TickStats | None = None
    max_speed: float = 0.0
    """Fastest joint speed while the fault lasted (rad/s)."""
    record: EpisodeRecord | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def survived(self) -> bool:
        return not self.problems

    def expect(self, ok: bool, problem: str) -> None:
        if not ok:
            self.problems.append(problem)

    def first_attempt(self) -> Any:
        if self.record is None or not self.record.subtasks:
            return None
        attempts = self.record.subtasks[0].attempts
        return attempts[0] if attempts else None


def _check_ticks(report: FaultReport) -> None:
    ticks = report.ticks
    if ticks is None:
        report.problems.append("no controller metrics during the fault")
        return
    report.expect(ticks.rate_hz >= 4.5, f"controller ticked at {ticks.rate_hz:.2f} Hz, not 5 Hz")
    report.expect(
        ticks.longest_gap_s < 2 * PERIOD_S,
        f"controller commands {ticks.longest_gap_s:.2f} s apart (a tick was missed)",
    )


def _check_end(report: FaultReport, watch: Watch) -> None:
    final = watch.states[-5:]
    report.expect(bool(final), "no robot/state at the end")
    speed = watch.max_speed([s.msg for s in final])
    report.expect(
        speed < AT_REST,
        f"the arm moves at {speed:.3f} rad/s after the episode (the controller's last motions "
        f"ended {[m.msg for m in watch.motions[-2:]]})",
    )


async def _lost_actor(watch: Watch, report: FaultReport, actor: str, injected: float) -> float:
    """After an actor's process was killed or frozen: its token gone, then back."""
    gone = await watch.liveliness_change(actor, alive=False, after=injected, timeout=10)
    report.detected_s = gone - injected
    back = await watch.liveliness_change(actor, alive=True, after=gone, timeout=90)
    report.recovered_s = back - injected
    return back


async def inject_sigkill(
    watch: Watch, actor: str = "reasoning", stage: str = "motion query", group: str = ""
) -> FaultReport:
    """SIGKILL ``actor``'s process while the episode is at ``stage`` (its query running)."""
    report = FaultReport(f"SIGKILL {group or actor} process")
    await watch.ready()
    pid = await watch.pid(actor)
    begun = time.monotonic()
    episode = await watch.start_episode()
    await watch.event(stage, after=begun, timeout=120)
    await asyncio.sleep(0.3)
    stats_from = await watch.reset_tick_stats()
    killed = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    back = await _lost_actor(watch, report, actor, killed)
    died = watch.runtime.line(f"group '{group or actor}' died (signal 9)", after=killed)
    report.supervisor_s = died.at - killed if died else None
    report.ticks = await watch.tick_stats(stats_from, back)
    report.max_speed = watch.max_speed(watch.states_between(killed, back))
    new_pid = await watch.pid(actor)
    report.record = await watch.finish_episode(episode, timeout=240)
    report.expect(died is not None, "the launcher did not report the group's death")
    report.expect(new_pid != pid, f"{actor} was not restarted (pid {pid} still serves)")
    _check_lost_attempt(report, actor)
    report.expect(report.max_speed < AT_REST, f"the arm moved ({report.max_speed:.3f} rad/s)")
    _check_ticks(report)
    _check_end(report, watch)
    return report


async def inject_sigstop(
    watch: Watch, actor: str = "reasoning", stage: str = "motion query"
) -> FaultReport:
    """SIGSTOP ``actor``'s process at ``stage``; SIGCONT it once its token is gone."""
    report = FaultReport(f"SIGSTOP {actor} process")
    await watch.ready()
    pid = await watch.pid(actor)
    begun = time.monotonic()
    episode = await watch.start_episode()
    await watch.event(stage, after=begun, timeout=120)
    await asyncio.sleep(0.3)
    stats_from = await watch.reset_tick_stats()
    with frozen(pid) as stopped:
        gone = await watch.liveliness_change(actor, alive=False, after=stopped, timeout=10)
        report.detected_s = gone - stopped
    back = await watch.liveliness_change(actor, alive=True, after=gone, timeout=30)
    report.recovered_s = back - stopped
    report.ticks = await watch.tick_stats(stats_from, back)
    report.max_speed = watch.max_speed(watch.states_between(stopped, back))
    same_pid = await watch.pid(actor)
    report.record = await watch.finish_episode(episode, timeout=240)
    lease = watch.runtime.lease_s
    report.expect(
        report.detected_s <= lease + 0.5,
        f"frozen {actor} detected after {report.detected_s:.2f} s; the lease is {lease:.1f} s",
    )
    report.expect(same_pid == pid, f"{actor} came back as pid {same_pid}, not the continued {pid}")
    # The frozen actor resumes right after its token is seen gone: its goal either ended as
    # lost (the usual case) or, when the reply it had ready reached the orchestrator first,
    # succeeded; both are defined behaviour (SIGKILL asserts the lost path on its own).
    first = report.first_attempt()
    if first is not None and first.outcome != "success":
        _check_lost_attempt(report, actor)
    report.expect(report.max_speed < AT_REST, f"the arm moved ({report.max_speed:.3f} rad/s)")
    _check_ticks(report)
    _check_end(report, watch)
    return report


def _check_lost_attempt(report: FaultReport, actor: str) -> None:
    """The attempt running when ``actor`` went away failed, naming it."""
    first = report.first_attempt()
    report.expect(first is not None, "the episode has no attempt")
    if first is not None:
        report.expect(first.outcome != "success", "the attempt during the fault succeeded")
        report.expect(
            actor in first.reason and "went away" in first.reason,
            f"the failed attempt does not say {actor!r} went away: {first.reason!r}",
        )


async def inject_controller_gone(watch: Watch, into_motion_s: float = 1.0) -> FaultReport:
    """SIGKILL the controller's process ``into_motion_s`` into the first motion."""
    report = FaultReport("controller gone (SIGKILL)")
    await watch.ready()
    pid = await watch.pid("controller")
    begun = time.monotonic()
    episode = await watch.start_episode()
    await watch.event("executing subtask 1", actor="controller", after=begun, timeout=180)
    await asyncio.sleep(into_motion_s)
    moving = watch.max_speed(watch.states_between(time.monotonic() - 0.3, time.monotonic()))
    killed, killed_ns = time.monotonic(), time.time_ns()
    os.kill(pid, signal.SIGKILL)
    hold = await watch.until(
        lambda: next(
            (s for s in list(watch.states) if s.msg.stamp_ns > killed_ns and s.msg.holding), None
        ),
        5,
        "robot/state holding after the controller died",
    )
    last_command = max(c.msg.stamp_ns for c in watch.commands)
    report.detected_s = (hold.msg.stamp_ns - killed_ns) / 1e9
    still = await watch.until(
        lambda: next(
            (
                s
                for s in list(watch.states)
                if s.msg.stamp_ns >= hold.msg.stamp_ns
                and max(map(abs, s.msg.joint_velocities)) < 0.01
            ),
            None,
        ),
        5,
        "the arm at rest after the hold",
    )
    report.still_s = (still.msg.stamp_ns - killed_ns) / 1e9
    back = await watch.liveliness_change("controller", alive=True, after=killed, timeout=90)
    report.recovered_s = back - killed
    died = watch.runtime.line("group 'control' died (signal 9)", after=killed)
    report.supervisor_s = died.at - killed if died else None
    report.max_speed = watch.max_speed(watch.states_between(still.at, back))
    report.record = await watch.finish_episode(episode, timeout=240)
    age = report.command_age_s = (hold.msg.stamp_ns - last_command) / 1e9
    report.expect(moving > AT_REST, f"the arm was not moving when the controller died ({moving})")
    report.expect(
        age <= WATCHDOG_S + SIM_LAG_S and report.detected_s <= WATCHDOG_S + SIM_LAG_S,
        f"the arm held {report.detected_s:.2f} s after the controller died (command {age:.2f} s "
        f"old); expected within the {WATCHDOG_S} s watchdog",
    )
    report.expect(report.still_s <= WATCHDOG_S + 0.5, f"still after {report.still_s:.2f} s")
    report.expect(report.max_speed < AT_REST, f"the held arm moved ({report.max_speed:.3f})")
    _check_lost_attempt(report, "controller")
    _check_end(report, watch)
    return report


class FakeVLM:
    """An OpenAI chat-completions endpoint on 127.0.0.1 that misbehaves as told (the
    :class:`ScriptedServer` of the backend tests); ``refuse()`` closes its port."""

    MODES = ("slow", "rate-limited", "garbage")

    def __init__(self) -> None:
        self.server = ScriptedServer([Reply(body=ok_body("openai"))])
        self.url = self.server.url + "/v1"

    def behave(self, mode: str, slow_s: float = 5.0, retry_after_s: float = 1.0) -> None:
        replies = {
            "slow": Reply(body=ok_body("openai"), delay_s=slow_s),
            "rate-limited": Reply(
                status=429,
                body={"error": {"message": "rate limited"}},
                headers={"retry-after": f"{retry_after_s:g}"},
            ),
            "garbage": Reply(body=ok_body("openai", "Sure! Here is what I would do: <html>")),
        }
        with self.server.lock:
            self.server.script = [replies[mode]]
            self.server.seen.clear()

    def close(self) -> None:
        self.server.close()


VLM_REASONS = {
    "slow": "did not answer within",
    "rate-limited": "HTTP 429",
    "garbage": "no JSON",
    "refused": "could not be reached",
}


def vlm_sets(url: str) -> list[str]:
    """A small VLM budget: 1 s timeout, one retry, one re-ask."""
    return [
        'reasoning.vlm.backend="openai"',
        'reasoning.vlm.model="fake-1"',
        f'reasoning.vlm.base_url="{url}"',
        'reasoning.vlm.api_key_env=""',
        "reasoning.vlm.timeout_s=1.0",
        "reasoning.vlm.max_retries=1",
        "reasoning.vlm.backoff_base_s=0.2",
        "reasoning.vlm.backoff_max_s=0.5",
        "reasoning.vlm.max_retry_after_s=5",
        "reasoning.reasks=1",
    ]


async def inject_vlm_fault(watch: Watch, mode: str, *, job: bool = False) -> FaultReport:
    """Run an episode (or, with ``job``, watch the one ``moka-rt run`` runs) while the VLM
    endpoint is ``mode`` (set on it beforehand); it must end with the reason, the controller
    at 5 Hz."""
    report = FaultReport(f"VLM {mode}")
    await watch.ready()
    begun = 0.0 if job else time.monotonic()
    episode = None if job else await watch.start_episode()
    planning = await watch.event("planning", after=begun, timeout=120)
    stats_from = await watch.reset_tick_stats()
    outcome = await watch.event("episode aborted", after=planning.at, timeout=120)
    report.detected_s = outcome.at - planning.at
    report.ticks = await watch.tick_stats(stats_from, outcome.at)
    report.max_speed = watch.max_speed(watch.states_between(planning.at, outcome.at))
    if episode is not None:
        report.record = await watch.finish_episode(episode, timeout=120)
    else:
        written = await watch.event("FAILURE", after=outcome.at, timeout=120)
        report.record = load_episode(Path(written.msg.data["folder"]) / "episode.json")
    record = report.record
    report.expect(not record.success, "the episode succeeded")
    report.expect(record.outcome == "reasoning_failure", f"outcome {record.outcome!r}")
    report.expect(
        VLM_REASONS[mode] in record.plan_error,
        f"the plan error does not say {VLM_REASONS[mode]!r}: {record.plan_error!r}",
    )
    report.expect(report.max_speed < AT_REST, f"the arm moved ({report.max_speed:.3f} rad/s)")
    _check_ticks(report)
    _check_end(report, watch)
    return report
