"""The ``grasping`` actor over real Zenoh: grasps on a task scene's depth image, the one
nearest the keypoint chosen, and a clear answer when no grasp is near it."""

from __future__ import annotations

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

[groups.world]
actors = ["sim"]

[groups.eyes]
actors = ["perception", "grasping"]

[sim]
task = "gift_preparation"
seed = 2
"""


async def test_grasps_on_the_perfume_nearest_its_keypoint(tmp_path):
    port = free_port()
    ns = f"g{port}"
    cfg = write_config(tmp_path / "g.toml", CONFIG.format(ns=ns, port=port))
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "eyes")):
            async with client_context(port, ns) as ctx:
                await ctx.wait_for_actors(["sim", "perception", "grasping"], timeout=60)
                marks = await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(object_grasped="perfume"),
                    msgs.MarksReply,
                    timeout=30,
                )
                (mask,) = marks.masks
                truth = await ctx.call("sim", "truth", msgs.Empty(), msgs.Truth)
                perfume = np.array(next(o.position for o in truth.objects if o.name == "perfume"))
                request = msgs.GraspRequest(
                    depth=marks.frame.depth,
                    intrinsics=marks.frame.intrinsics,
                    extrinsics=marks.frame.extrinsics,
                    box=mask.box,
                    mask=mask.mask,
                    keypoint=perfume.tolist(),
                    max_distance=0.05,
                )
                reply = await ctx.call("grasping", "propose", request, msgs.GraspReply, timeout=30)
                assert 1 <= len(reply.grasps) <= 30
                scores = [g.score for g in reply.grasps]
                assert scores == sorted(scores, reverse=True)
                chosen = reply.grasps[reply.selected]
                assert np.linalg.norm(np.array(chosen.position[:2]) - perfume[:2]) < 0.05
                assert 0.005 < chosen.width < 0.08
                far = msgspec_replace(
                    request, keypoint=(perfume + np.array([0.0, 0.3, 0.0])).tolist()
                )
                missed = await ctx.call("grasping", "propose", far, msgs.GraspReply, timeout=30)
                assert missed.selected == -1 and "nearest" in missed.selection_error


def msgspec_replace(message, **changes):
    import msgspec

    return msgspec.structs.replace(message, **changes)
