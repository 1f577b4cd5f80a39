"""The policy actor and the sim in lockstep, across processes: a freshly trained student
drives the arm with twist commands at the 5 Hz control rate, and holds it when stopped."""

from __future__ import annotations

import asyncio

import numpy as np
import torch

from moka_rt import msgs
from moka_rt.policy.checkpoint import save_checkpoint
from moka_rt.policy.data import DemonstrationSet
from moka_rt.policy.messages import PolicyStart, PolicyStatus
from moka_rt.policy.model import PolicyConfig
from moka_rt.policy.text import encode_instruction
from moka_rt.policy.train import TrainConfig, train_policy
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
clock = "lockstep"
lease_ms = 1000

[groups.world]
actors = ["sim"]

[groups.brain]
actors = ["policy"]
classes = {{ policy = "actors.policy:PolicyActor" }}

[sim]
task = "drawer_closing"
width = 320
height = 240

[policy]
checkpoint = "{checkpoint}"
"""
VX = 0.05


def tiny_student(path, action_noise: float = 1e-5) -> None:
    """A student that learned one thing: move along +x at VX with the gripper half open (with
    a large ``action_noise`` its actions depend on what it sees instead)."""
    torch.set_num_threads(1)
    config = PolicyConfig(image_size=32, image_features=8, hidden=32)
    rng = np.random.default_rng(0)
    n = 32
    images = rng.integers(0, 255, (n, 3, 3, 32, 32), dtype=np.uint8)
    states = rng.normal(0, 1, (n, 15)).astype(np.float32)
    actions = np.tile(np.array([VX, 0, 0, 0, 0, 0, 0.04], np.float32), (n, 1))
    actions += rng.normal(0, action_noise, actions.shape).astype(np.float32)
    text = np.tile(encode_instruction("close the drawer", config.text_dim), (n, 1))
    data = DemonstrationSet.from_arrays(images, states, text, actions)
    result = train_policy(data, config, TrainConfig(steps=5, batch_size=8))
    save_checkpoint(path, result.model, data.normalization)


async def holding(commands) -> None:
    """Wait until the stopped policy holds the arm with pose commands (it has robot states:
    its first tick after startup may be a zero twist), and drop what came before."""
    while (await commands.next(timeout=30)).mode != "pose":
        pass
    while commands.poll() is not None:
        pass


async def test_the_student_drives_the_arm_with_twists_at_5_hz(tmp_path):
    checkpoint = tmp_path / "student.pt"
    tiny_student(checkpoint)
    port = free_port()
    ns = f"k{port}"
    text = CONFIG.format(ns=ns, port=port, checkpoint=checkpoint)
    cfg = write_config(tmp_path / "c.toml", text)
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "brain")):
            async with client_context(port, ns) as ctx:
                commands = ctx.subscribe("robot/command", msgs.RobotCommand, queue=256)
                states = ctx.subscribe("robot/state", msgs.RobotState)
                await ctx.wait_for_actors(["sim", "policy"], timeout=60)
                await holding(commands)
                while states.latest() is None:
                    await asyncio.sleep(0.05)
                before = np.array(states.latest().ee_position)
                status = await ctx.call(
                    "policy",
                    "start",
                    PolicyStart(instruction="close the drawer", subtask=1),
                    PolicyStatus,
                )
                assert status.running and status.subtask == 1
                twists: list[msgs.RobotCommand] = []
                while len(twists) < 10:
                    command = await commands.next(timeout=30)
                    if command.mode == "twist":
                        twists.append(command)
                stopped = await ctx.call("policy", "stop", msgs.Empty(), PolicyStatus)
                assert not stopped.running and stopped.ticks >= 10
                holds = []
                while len(holds) < 3:
                    command = await commands.next(timeout=30)
                    if command.mode == "pose":
                        holds.append(command)
                after = np.array(states.latest().ee_position)

    stamps = np.array([c.stamp_ns for c in twists])
    np.testing.assert_array_equal(np.diff(stamps), 200_000_000)
    linear = np.array([c.linear for c in twists])
    np.testing.assert_allclose(linear[:, 0], VX, atol=0.01)
    np.testing.assert_allclose(linear[:, 1:], 0, atol=0.01)
    assert all(abs(c.gripper - 0.04) < 0.01 for c in twists)
    assert after[0] - before[0] > 0.05, (before, after)
    assert np.abs(after[1:] - before[1:]).max() < 0.02
