"""Benchmark: reliability under injected faults, in real simulated MOKA episodes.

Injects each fault ``--repeat`` times into ``drawer_closing`` episodes (``moka-rt run``,
realtime, 1 s lease, reasoning/perception/control restarted on failure; the harness of
tests/test_faults.py) and prints the reliability table: fault, injected, survived (its defined
behaviour seen), detection time, recovery time, and the controller's tick lateness and command
rate while the fault lasted (not for the controller gone). Detection is, for SIGKILL and
SIGSTOP, injection -> the actor's liveliness token gone (and, SIGKILL, the launcher's 'died'
line); for the controller gone, its kill -> the sim's watchdog holding the arm; for the VLM
faults, the plan query -> the episode ending with the reason.

    python tests/benchmarks/bench_faults.py [--repeat 1] [--only sigkill,sigstop,controller,vlm]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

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

log = logging.getLogger("bench_faults")
GROUPS = ("sigkill", "sigstop", "controller", "vlm")


async def guarded(name: str, run: Callable[[], Awaitable[FaultReport]]) -> FaultReport:
    """The scenario's report; a scenario that stops on something not seen is not survived."""
    try:
        return await run()
    except (AssertionError, TimeoutError, OSError) as exc:
        return FaultReport(name, problems=[str(exc).splitlines()[0]])


async def process_faults(workdir: Path, repeat: int, only: set[str]) -> list[FaultReport]:
    plan: list[tuple[str, Callable[[Watch], Awaitable[FaultReport]]]] = []
    if "sigkill" in only:
        plan.append(("SIGKILL reasoning process", lambda w: inject_sigkill(w, "reasoning")))
    if "sigstop" in only:
        plan.append(("SIGSTOP reasoning process", lambda w: inject_sigstop(w, "reasoning")))
    if "controller" in only:
        plan.append(("controller gone (SIGKILL)", inject_controller_gone))
    if not plan:
        return []
    reports = []
    with Runtime("drawer_closing", workdir / "process", *PROCESS_FAULT_SETS) as runtime:
        runtime.wait_line("router listening", 120)
        async with Watch(runtime).open() as watch:
            for _ in range(repeat):
                for name, inject in plan:
                    reports.append(await guarded(name, lambda i=inject: i(watch)))
                    log.info("%s", _line(reports[-1]))
    return reports


async def vlm_faults(workdir: Path, repeat: int) -> list[FaultReport]:
    reports = []
    vlm = FakeVLM()
    try:
        with Runtime(
            "drawer_closing",
            workdir / "vlm",
            "orchestrator.run_on_start=false",
            *vlm_sets(vlm.url),
        ) as runtime:
            runtime.wait_line("router listening", 120)
            async with Watch(runtime).open() as watch:
                for _ in range(repeat):
                    for mode in FakeVLM.MODES:
                        vlm.behave(mode, slow_s=3.0, retry_after_s=1.0)
                        reports.append(
                            await guarded(f"VLM {mode}", lambda m=mode: inject_vlm_fault(watch, m))
                        )
                        log.info("%s", _line(reports[-1]))
    finally:
        vlm.close()
    for n in range(repeat):
        nobody = f"http://127.0.0.1:{free_port()}/v1"
        with Runtime(
            "drawer_closing", workdir / f"refused{n}", *vlm_sets(nobody), *REFUSED_RETRIES
        ) as runtime:
            runtime.wait_line("router listening", 120)
            async with Watch(runtime).open() as watch:
                report = await guarded(
                    "VLM refused", lambda w=watch: inject_vlm_fault(w, "refused", job=True)
                )
            code = runtime.wait(timeout=60)
            report.expect(code == 1, f"moka-rt run exited {code}, expected 1")
            reports.append(report)
            log.info("%s", _line(report))
    return reports


def _line(report: FaultReport) -> str:
    return f"{report.fault}: {'survived' if report.survived else 'NOT survived'} " + (
        "; ".join(report.problems)
    )


def _ms(values: list[float]) -> str:
    return f"{np.median(values):.2f} / {max(values):.2f}" if values else "-"


def table(reports: list[FaultReport]) -> str:
    rows = [
        "| fault | injected | survived | detection s (median / max) | recovery s (median) "
        "| tick lateness ms p50 / p99 / max | commands Hz (min) |",
        "|---|---|---|---|---|---|---|",
    ]
    for fault in dict.fromkeys(r.fault for r in reports):
        group = [r for r in reports if r.fault == fault]
        detected = [r.detected_s for r in group if r.detected_s is not None]
        recovered = [r.recovered_s for r in group if r.recovered_s is not None]
        ticks = [r.ticks for r in group if r.ticks is not None]
        lateness = (
            f"{np.median([t.p50_ms for t in ticks]):.2f} / {max(t.p99_ms for t in ticks):.2f} / "
            f"{max(t.max_ms for t in ticks):.2f}"
            if ticks
            else "-"
        )
        rate = f"{min(t.rate_hz for t in ticks):.2f}" if ticks else "-"
        recovery = f"{np.median(recovered):.2f}" if recovered else "-"
        survived = sum(r.survived for r in group)
        rows.append(
            f"| {fault} | {len(group)} | {survived} | {_ms(detected)} | {recovery} | "
            f"{lateness} | {rate} |"
        )
    return "\n".join(rows)


async def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="injections of each fault")
    parser.add_argument("--only", default=",".join(GROUPS), help=f"subset of {','.join(GROUPS)}")
    args = parser.parse_args()
    only = set(args.only.split(","))
    unknown = only - set(GROUPS)
    if unknown:
        parser.error(f"unknown faults {sorted(unknown)}; expected some of {', '.join(GROUPS)}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        reports = await process_faults(Path(tmp), args.repeat, only)
        if "vlm" in only:
            reports += await vlm_faults(Path(tmp), args.repeat)
    print(table(reports))
    for report in reports:
        for problem in report.problems:
            print(f"- {report.fault}: {problem}")
        if report.record is not None:
            print(f"  {report.fault}: episode {report.record.outcome}")
            for sub in report.record.subtasks:
                for attempt in sub.attempts:
                    print(f"    attempt {attempt.attempt}: {attempt.outcome} {attempt.reason[:90]}")
    print(
        f"{len(reports)} faults injected, {sum(r.survived for r in reports)} survived, "
        f"{time.monotonic() - started:.0f} s"
    )
    return 0 if all(r.survived for r in reports) else 1


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
