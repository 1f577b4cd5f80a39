"""Benchmark: fuzz every key of a running MOKA-RT and count what the runtime dropped.

Starts sim, controller, perception, grasping, reasoning (oracle), orchestrator and recorder
in-process over real Zenoh on loopback (one session per group), then sends ``--n`` bad payloads
to every key an actor subscribes to and every method it serves (keys taken from the actors'
contexts) and prints: keys fuzzed, messages sent, drops counted, actors alive, time.

    python tests/benchmarks/bench_fuzz.py [--n 1000] [--seed 0]
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import moka_rt.sim  # noqa: F401  (headless MuJoCo before anything imports it)
from moka_rt import msgs
from tests.fuzz_harness import (
    ACTORS,
    FuzzReport,
    fuzz_methods,
    fuzz_robot_command,
    fuzz_subscriptions,
    running_runtime,
)
from tests.kernel_harness import free_port

COUNTERS = ("decode_errors", "bad_requests", "unknown_methods", "bad_commands")


def totals(rt) -> dict[str, float]:
    out = dict.fromkeys((*COUNTERS, "superseded"), 0.0)
    for ctx in rt.contexts.values():
        values = ctx.metrics_snapshot()
        for name in COUNTERS:
            out[name] += values.get(name, 0)
        out["superseded"] += sum(s.superseded for s in ctx.subscriptions)
    return out


async def main(n: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        started = time.monotonic()
        async with running_runtime(Path(tmp), free_port()) as rt:
            startup = time.monotonic() - started
            before = totals(rt)
            report = FuzzReport()
            t0 = time.monotonic()
            subs = await fuzz_subscriptions(rt, rng, n, report)
            sub_sent = report.sent
            arm = await fuzz_robot_command(rt, rng, n, report)
            cmd_sent = report.sent - sub_sent
            requests = await fuzz_methods(rt, rng, n, report)
            elapsed = time.monotonic() - t0
            after = totals(rt)
            alive = 0
            for actor in ACTORS:
                info = await rt.client.call(actor, "_info", msgs.Empty(), msgs.ActorInfo)
                alive += info.name == actor
            failures = rt.failures()
    delta = {k: int(after[k] - before[k]) for k in after}
    req_sent = report.sent - sub_sent - cmd_sent
    sub_bad = sum({key: bad for (_, key), (_, _, bad) in subs.items()}.values())
    print(f"startup                 {startup:.1f} s")
    print(f"keys fuzzed             {len(set(report.keys))} (subscribed and served)")
    print(f"messages sent           {report.sent} ({n} generated per key)")
    print(f"  subscriptions         {sub_sent} put ({sub_bad} undecodable)")
    print(
        f"  robot/command         {cmd_sent} ({arm['undecodable']} undecodable, {arm['crafted']} "
        "decodable but invalid)"
    )
    print(
        f"  requests              {req_sent} ({sum(requests.values())} bad, the rest to "
        f"methods that do not exist); {report.skipped_valid} valid by chance, not sent"
    )
    print(f"error replies           {report.error_replies} of {req_sent} requests")
    print(
        f"drops counted           bad_requests {delta['bad_requests']}, unknown_methods "
        f"{delta['unknown_methods']}, decode_errors {delta['decode_errors']}, bad_commands "
        f"{delta['bad_commands']}, superseded before decoding {delta['superseded']} "
        "(fuzz and real traffic)"
    )
    print(f"accounting problems     {len(report.problems)}")
    for problem in report.problems[:10]:
        print(f"  {problem}")
    print(f"arm moved by garbage    {arm['moved_m'] * 1000:.2f} mm")
    print(f"actors alive            {alive}/{len(ACTORS)} {' '.join(failures)}")
    print(f"fuzzing time            {elapsed:.1f} s")
    return 0 if alive == len(ACTORS) and not report.problems and not failures else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=1000, help="payloads generated per key")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sys.exit(asyncio.run(main(args.n, args.seed)))
