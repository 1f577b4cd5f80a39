"""The ``perception`` actor end to end on a task scene: marks on the segmented objects, their
metadata, and deprojection of the marks with the simulator's cameras."""

from __future__ import annotations

import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.perception import decode_png, deproject
from moka_rt.runtime import RemoteError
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
actors = ["perception"]

[sim]
task = "table_wiping"
seed = 1
"""


async def test_marks_on_a_task_scene(tmp_path):
    port = free_port()
    ns = f"p{port}"
    cfg = write_config(tmp_path / "p.toml", CONFIG.format(ns=ns, port=port))
    async with router(port):
        with spawn(group_process(cfg, "world")), spawn(group_process(cfg, "eyes")):
            async with client_context(port, ns) as ctx:
                await ctx.wait_for_actors(["sim", "perception"], timeout=60)
                reply = await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(object_grasped="glasses", object_unattached="glasses_case"),
                    msgs.MarksReply,
                    timeout=30,
                )
                annotated = decode_png(reply.annotated_png)
                rgb = reply.frame.rgb.to_numpy()
                assert annotated.shape == rgb.shape and not np.array_equal(annotated, rgb)
                ms = reply.markset
                assert (ms.width, ms.height, ms.grid_rows, ms.grid_cols) == (640, 480, 5, 5)
                assert len(ms.tiles) == 25
                labels = {m.label: m for m in ms.marks}
                assert {f"P{i}" for i in range(1, 7)} <= set(labels)
                assert {f"Q{i}" for i in range(1, 7)} <= set(labels)
                masks = {m.name: m.mask.to_numpy().astype(bool) for m in reply.masks}
                for mark in ms.marks:
                    assert masks[mark.object][mark.y, mark.x], f"{mark.label} off its object"
                    x0, y0, x1, y1 = next(m.box for m in reply.masks if m.name == mark.object)
                    assert x0 <= mark.x < x1 and y0 <= mark.y < y1

                truth = await ctx.call("sim", "truth", msgs.Empty(), msgs.Truth)
                glasses = next(o for o in truth.objects if o.name == "glasses")
                depth = reply.frame.depth.to_numpy()
                K, T = np.array(reply.frame.intrinsics), np.array(reply.frame.extrinsics)
                centre = labels["P1"]
                point = deproject((centre.x, centre.y), depth, K, T, mask=masks["glasses"])
                assert np.linalg.norm(point[:2] - np.array(glasses.position[:2])) < 0.08
                assert abs(point[2] - glasses.position[2]) < 0.05

                with pytest.raises(RemoteError) as missing:
                    await ctx.call(
                        "perception",
                        "marks",
                        msgs.MarksRequest(object_grasped="unicorn"),
                        msgs.MarksReply,
                        timeout=30,
                    )
                # The sim's own error, which tells the orchestrator the plan named an object
                # the scene does not have.
                assert "unicorn" in missing.value.remote_message
                assert "(unknown)" in missing.value.remote_message

                # Where the time went; without the frame's RGB (the orchestrator's request
                # when the check is the simulator's) the rest of the reply is the same.
                assert set(reply.timings) == {"frame", "segment", "annotate"}
                assert all(0 < seconds < 30 for seconds in reply.timings.values())
                lean = await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(
                        object_grasped="glasses", object_unattached="glasses_case", frame_rgb=False
                    ),
                    msgs.MarksReply,
                    timeout=30,
                )
                assert lean.frame.rgb.to_numpy().shape == (0, 0, 3)
                assert lean.frame.depth.to_numpy().shape == (480, 640)
                assert [m.name for m in lean.masks] == ["glasses", "glasses_case"]
                assert decode_png(lean.annotated_png).shape == (480, 640, 3)

                push = await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(object_unattached="broom"),
                    msgs.MarksReply,
                    timeout=30,
                )
                assert all(m.label.startswith("Q") for m in push.markset.marks)

                # The no-hierarchy image: every visible object, one letter each, in the order
                # asked; a part before its whole keeps its pixels; a name not found is left out.
                every = await ctx.call(
                    "perception",
                    "marks",
                    msgs.MarksRequest(objects=["broom", "unicorn", "glasses", "glasses_case"]),
                    msgs.MarksReply,
                    timeout=30,
                )
                names = [m.name for m in every.masks]
                assert names == ["broom", "glasses", "glasses_case"]
                letters = {m.object: m.label[0] for m in every.markset.marks}
                assert letters == {"broom": "P", "glasses": "Q", "glasses_case": "R"}
                stacked = np.stack([m.mask.to_numpy().astype(bool) for m in every.masks])
                assert stacked.sum(axis=0).max() == 1, "each pixel belongs to one object"
                for mark in every.markset.marks:
                    assert stacked[names.index(mark.object), mark.y, mark.x]
