"""The policy actor's episodes in lockstep, across processes: an episode the actor runs itself
(the sim reset at a tick, the checks and the time limit at ticks) takes the same actions every
time its seed is run, whatever the world did before it (another episode, idle ticks)."""

from __future__ import annotations

import asyncio

from moka_rt import msgs
from moka_rt.policy.messages import PolicyStart, PolicyStatus
from tests.kernel_harness import (
    client_context,
    free_port,
    group_process,
    router,
    spawn,
    write_config,
)
from tests.test_actor_policy import CONFIG, holding, tiny_student


def episodes_of(commands: list[msgs.RobotCommand]) -> list[tuple[list, list]]:
    """The runs of consecutive twist commands (one per episode: the reset tick's, then the
    student's), each with the pose command that followed it (the hold where it ended)."""
    episodes: list[tuple[list, list]] = []
    twists: list = []
    for command in commands:
        if command.mode == "twist":
            twists.append((command.linear, command.angular, command.gripper))
        elif twists:
            episodes.append((twists, [*command.position, *command.quaternion, command.gripper]))
            twists = []
    return episodes


async def test_an_episode_of_one_seed_takes_the_same_actions_whatever_ran_before(tmp_path):
    checkpoint = tmp_path / "student.pt"
    tiny_student(checkpoint, action_noise=0.05)
    port = free_port()
    ns = f"k{port}"
    text = CONFIG.format(ns=ns, port=port, checkpoint=checkpoint)
    cfg = write_config(tmp_path / "c.toml", text)
    statuses: list[PolicyStatus] = []
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "brain")):
            async with client_context(port, ns) as ctx:
                commands = ctx.subscribe("robot/command", msgs.RobotCommand, queue=1024)
                await ctx.wait_for_actors(["sim", "policy"], timeout=60)
                await holding(commands)
                # Seed 3, another seed, seed 3 again; idle ticks of different lengths between
                # them (the world steps on under the policy's holds).
                for seed, idle_s in ((3, 0.2), (5, 1.0), (3, 0.5)):
                    await asyncio.sleep(idle_s)
                    start = PolicyStart(
                        instruction="Close the drawer.",
                        check_period_s=0.2,
                        time_limit_s=1.6,
                        reset=True,
                        task="drawer_closing",
                        seed=seed,
                    )
                    status = await ctx.call("policy", "start", start, PolicyStatus)
                    while status.running:
                        await asyncio.sleep(0.1)
                        status = await ctx.call("policy", "status", msgs.Empty(), PolicyStatus)
                    statuses.append(status)
                await asyncio.sleep(0.5)
                received = []
                while (command := commands.poll()) is not None:
                    received.append(command)

    first, other, again = episodes_of(received)
    assert len(first[0]) == 1 + 8, "the reset tick and 1.6 s of the student's ticks"
    assert first == again
    assert first[0][1:] != other[0][1:], "another seed: other frames, other actions"
    assert statuses[0].results == statuses[2].results
    (result,) = statuses[0].results
    assert (result.success, result.ticks) == (False, 8)
    assert "still false after 1.6 s" in result.reason
