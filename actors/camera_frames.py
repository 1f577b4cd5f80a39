"""The frames of several cameras at once: the sim's ``capture`` of each, asked together and not
published (the recorder and the policy actor take them once per control tick)."""

from __future__ import annotations

import asyncio
from collections.abc import Iterable

from moka_rt import msgs
from moka_rt.runtime import ActorContext


async def capture_frames(
    ctx: ActorContext, cameras: Iterable[str], timeout: float
) -> list[msgs.CameraFrame]:
    """One fresh frame per camera, in the cameras' order; a :class:`CallError` when any fails."""
    return list(
        await asyncio.gather(
            *(
                ctx.call(
                    "sim",
                    "capture",
                    msgs.CaptureRequest(camera=camera, publish=False),
                    msgs.CameraFrame,
                    timeout=timeout,
                )
                for camera in cameras
            )
        )
    )
