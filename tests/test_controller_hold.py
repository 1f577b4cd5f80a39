"""The controller's hold after the robot state was stale: a robot that stopped on its own
watchdog (a cut link, a controller cut off) is held where it stands once its state is fresh
again, never driven back to the target from before the gap."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from moka_rt import msgs
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)

CONFIG = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000

[groups.control]
actors = ["controller"]
"""

BEFORE = [0.45, 0.0, 0.50]
AFTER = [0.51, 0.03, 0.56]
"""Where the arm was when the state stopped, and where it came to rest meanwhile (6 cm away,
as seen across a cut link)."""


def _state(seq: int, position: list[float]) -> msgs.RobotState:
    return msgs.RobotState(
        stamp_ns=time.time_ns(),
        seq=seq,
        joint_positions=[0.0, -0.8, 0.0, -2.4, 0.0, 1.6, 0.8],
        joint_velocities=[0.0] * 7,
        ee_position=position,
        ee_quaternion=[0.0, 1.0, 0.0, 0.0],
        gripper_width=0.08,
    )


async def _publish_states(ctx, position: list[float], seconds: float, seq: int) -> int:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        seq += 1
        ctx.publish("robot/state", _state(seq, position))
        await asyncio.sleep(0.02)
    return seq


async def test_after_a_stale_state_the_controller_holds_where_the_arm_is(tmp_path):
    port = free_port()
    ns = f"h{port}"
    cfg = write_config(tmp_path / "c.toml", CONFIG.format(ns=ns, port=port))
    async with router(port):
        with spawn(group_process(cfg, "control")):
            async with client_context(port, ns) as ctx:
                commands = ctx.subscribe("robot/command", msgs.RobotCommand)
                await ctx.wait_for_actors(["controller"], timeout=60)
                seq = await _publish_states(ctx, BEFORE, 1.5, 0)
                held = commands.latest()
                assert held is not None and np.allclose(held.position, BEFORE)
                await asyncio.sleep(1.5)  # no state: stale (state_timeout_s is 0.5 s)
                await _publish_states(ctx, AFTER, 1.5, seq)
                after = commands.latest()
                assert after is not None and after.seq > held.seq
                assert np.allclose(after.position, AFTER), (
                    f"held {after.position}, expected where the arm is now {AFTER}"
                )
