"""Faults injected into real simulated MOKA episodes (``moka-rt run
configs/sim/drawer_closing.toml``, realtime, 1 s lease), each with its defined behaviour
asserted:

- an actor's process killed (SIGKILL) in the middle of its query: the supervisor restarts it,
  the attempt fails naming the actor, the arm holds still, the controller keeps 5 Hz;
- a process frozen (SIGSTOP): its token is gone within the lease, it rejoins after SIGCONT;
- the controller killed during a motion: the sim's watchdog holds the arm within 0.5 s;
- the VLM endpoint slow, rate-limiting (429 + Retry-After), answering garbage or refusing
  connections: the episode ends with the reason after its small budget, the arm at rest, the
  controller at 5 Hz, and ``moka-rt run`` exits non-zero.

The process faults share one runtime, the VLM faults another (episodes requested with the
orchestrator's ``episode`` goal); the refused endpoint runs the episode as the job of
``moka-rt run`` to see its exit code.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import pytest

from tests.fault_harness import Runtime, Watch
from tests.fault_scenarios import (
    PROCESS_FAULT_SETS,
    REFUSED_RETRIES,
    FakeVLM,
    FaultReport,
    inject_controller_gone,
    inject_sigkill,
    inject_sigstop,
    inject_vlm_fault,
    vlm_sets,
)
from tests.kernel_harness import free_port

log = logging.getLogger(__name__)


def survived(report: FaultReport, runtime: Runtime) -> None:
    log.info("%s: %s", report.fault, report)
    assert report.survived, (
        "\n".join(report.problems) + "\n--- moka-rt run:\n" + runtime.output[-4000:]
    )


@pytest.fixture(scope="class")
def process_runtime(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Runtime]:
    """The oracle thinking THINK_S per query; reasoning, perception and control restarted."""
    with Runtime(
        "drawer_closing", tmp_path_factory.mktemp("process-faults"), *PROCESS_FAULT_SETS
    ) as runtime:
        runtime.wait_line("router listening", 120)
        yield runtime


@pytest.fixture(scope="class")
def vlm() -> Iterator[FakeVLM]:
    vlm = FakeVLM()
    yield vlm
    vlm.close()


@pytest.fixture(scope="class")
def vlm_runtime(tmp_path_factory: pytest.TempPathFactory, vlm: FakeVLM) -> Iterator[Runtime]:
    """Reasoning on the fake OpenAI endpoint with a small budget."""
    with Runtime(
        "drawer_closing",
        tmp_path_factory.mktemp("vlm-faults"),
        "orchestrator.run_on_start=false",
        *vlm_sets(vlm.url),
    ) as runtime:
        runtime.wait_line("router listening", 120)
        yield runtime


class TestProcessFaults:
    async def test_sigkill_restarts_the_actor_and_fails_the_attempt_with_the_reason(
        self, process_runtime: Runtime
    ) -> None:
        runtime = process_runtime
        async with Watch(runtime).open() as watch:
            report = await inject_sigkill(watch, "reasoning")
        survived(report, runtime)
        assert report.detected_s is not None and report.detected_s < 1.0
        assert report.supervisor_s is not None and report.supervisor_s < 1.0
        assert "restart 1/10" in runtime.output
        first = report.first_attempt()
        assert first.outcome == "execution_failure" and "reasoning/motion" in first.reason
        early = [a.reason for a in report.record.subtasks[0].attempts[1:] if "NoSuch" in a.reason]
        assert not early, (
            "the retries ran before the supervisor had restarted reasoning "
            f"({report.recovered_s:.1f} s): the orchestrator does not wait for a lost peer: {early}"
        )

    async def test_sigstop_is_detected_within_the_lease_and_rejoins_after_sigcont(
        self, process_runtime: Runtime
    ) -> None:
        runtime = process_runtime
        async with Watch(runtime).open() as watch:
            report = await inject_sigstop(watch, "reasoning")
        survived(report, runtime)
        assert report.detected_s is not None and 0.5 < report.detected_s <= runtime.lease_s + 0.5
        assert report.recovered_s is not None and report.recovered_s < report.detected_s + 5

    async def test_controller_gone_the_arm_holds_within_the_watchdog(
        self, process_runtime: Runtime
    ) -> None:
        runtime = process_runtime
        async with Watch(runtime).open() as watch:
            report = await inject_controller_gone(watch)
        survived(report, runtime)
        assert report.command_age_s is not None and report.command_age_s <= 0.6
        assert report.supervisor_s is not None and report.supervisor_s < 1.0


class TestVLMFaults:
    @pytest.mark.parametrize("mode", FakeVLM.MODES)
    async def test_the_episode_ends_with_the_reason_and_the_controller_keeps_5hz(
        self, vlm_runtime: Runtime, vlm: FakeVLM, mode: str
    ) -> None:
        runtime = vlm_runtime
        vlm.behave(mode, slow_s=3.0, retry_after_s=1.0)
        async with Watch(runtime).open() as watch:
            report = await inject_vlm_fault(watch, mode)
        survived(report, runtime)
        # The budget: one retry of the request (slow, 429) or one re-ask (garbage).
        asked = [s.at for s in vlm.server.seen]
        assert len(asked) == 2, asked
        if mode == "rate-limited":
            assert asked[1] - asked[0] >= 0.95, "Retry-After was not honoured"
        assert report.detected_s is not None and report.detected_s < 15


async def test_a_refused_endpoint_ends_moka_rt_run_with_exit_code_1(tmp_path) -> None:
    nobody = f"http://127.0.0.1:{free_port()}/v1"
    with Runtime("drawer_closing", tmp_path, *vlm_sets(nobody), *REFUSED_RETRIES) as runtime:
        runtime.wait_line("router listening", 120)
        async with Watch(runtime).open() as watch:
            report = await inject_vlm_fault(watch, "refused", job=True)
        code = runtime.wait(timeout=60)
    survived(report, runtime)
    assert code == 1, runtime.output[-3000:]
    assert "could not be reached" in runtime.output and "FAILURE" in runtime.output
