"""The ``perception`` actor: ``perception/marks`` segments a subtask's objects on a fresh camera
frame, proposes keypoints and draws the marks and the grid (CPU work in a worker thread)."""

from __future__ import annotations

import time
from typing import Literal

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.perception.errors import ObjectNotFoundError
from moka_rt.perception.segmenter import Segmenter
from moka_rt.runtime import Actor

NO_RGB = msgs.Array.from_numpy(np.zeros((0, 0, 3), dtype=np.uint8))
"""The frame's RGB in a reply to a :class:`msgs.MarksRequest` with ``frame_rgb`` false."""


class PerceptionConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    segmenter: Literal["sim", "http"] = "sim"
    """``sim``: the sim actor's segmentation render; ``http``: a segmentation server."""
    segmenter_url: str = "http://127.0.0.1:8765"
    segmenter_timeout_s: float = 30.0
    segmenter_retries: int = 3
    frame_source: Literal["capture", "stream"] = "capture"
    """``capture``: ask ``camera_actor`` for a frame; ``stream``: newest frame on the camera key."""
    camera_actor: str = "sim"
    stream_timeout_s: float = 2.0
    call_timeout_s: float = 10.0
    grid_rows: int = 5
    grid_cols: int = 5
    num_boundary: int = 5
    """Boundary candidates per object (plus the centre)."""
    min_area: int = 50
    """Smallest mask (pixels) that gets marks."""


class PerceptionActor(Actor[PerceptionConfig]):
    Config = PerceptionConfig

    async def setup(self) -> None:
        from moka_rt.perception import HttpSegmenter

        cfg = self.config
        self.http_segmenter = None
        if cfg.segmenter == "http":
            self.http_segmenter = HttpSegmenter(
                cfg.segmenter_url,
                timeout_s=cfg.segmenter_timeout_s,
                max_retries=cfg.segmenter_retries,
            )
        self._frames: dict[str, object] = {}
        self.ctx.serve("marks", self.marks, msgs.MarksRequest)

    def _segmenter(
        self, camera: str, frame_seq: int = -1, captured: dict[str, np.ndarray] | None = None
    ) -> Segmenter:
        """The configured segmenter; the sim's segments the captured frame ``frame_seq`` (its
        segmentation was rendered with it), or renders one now for -1. ``captured``: masks
        that came with the frame, which answer a request for names among them without a
        call."""
        from moka_rt.perception import SimSegmenter

        if self.http_segmenter is not None:
            return self.http_segmenter
        known = captured or {}

        async def sim_masks(names: list[str]) -> dict[str, np.ndarray]:
            if names and all(name in known for name in names):
                return {name: known[name] for name in names}
            return await self._sim_masks(names, camera, frame_seq)

        return SimSegmenter(sim_masks)

    async def _sim_masks(
        self, names: list[str], camera: str, frame_seq: int
    ) -> dict[str, np.ndarray]:
        reply = await self.ctx.call(
            self.config.camera_actor,
            "segment",
            msgs.SegmentRequest(names=list(names), camera=camera, frame_seq=frame_seq),
            msgs.SegmentReply,
            timeout=self.config.call_timeout_s,
        )
        return {m.name: m.mask.to_numpy().astype(bool) for m in reply.masks}

    async def _frame(
        self, camera: str, names: list[str]
    ) -> tuple[msgs.CameraFrame, int, dict[str, np.ndarray]]:
        """A fresh frame of ``camera``, the seq its sim segmentation is kept under (-1: none
        kept, e.g. a streamed frame), and the masks of ``names`` that came with it (the sim
        segments them in the capture's render job, which saves the ``sim/segment`` call)."""
        if self.config.frame_source == "capture":
            segmented = self.http_segmenter is None
            frame = await self.ctx.call(
                self.config.camera_actor,
                "capture",
                msgs.CaptureRequest(
                    camera=camera, segmentation=segmented, segment=names if segmented else []
                ),
                msgs.CameraFrame,
                timeout=self.config.call_timeout_s,
            )
            captured = {m.name: m.mask.to_numpy() for m in frame.masks}
            if frame.masks:
                frame = msgspec.structs.replace(frame, masks=[])
            return frame, frame.seq if segmented else -1, captured
        sub = self._frames.get(camera)
        if sub is None:
            sub = self._frames[camera] = self.ctx.subscribe(
                self.ctx.keys.camera(camera), msgs.CameraFrame
            )
        return await sub.next(timeout=self.config.stream_timeout_s), -1, {}

    async def marks(self, req: msgs.MarksRequest) -> msgs.MarksReply:
        from moka_rt.perception.annotate import annotate_objects, annotate_subtask

        started = time.perf_counter()
        subtask_names = [n for n in (req.object_grasped, req.object_unattached) if n]
        names = list(req.objects) if req.objects else subtask_names
        frame, frame_seq, captured = await self._frame(req.camera, names)
        timings = {"frame": time.perf_counter() - started}
        segmenter = self._segmenter(req.camera, frame_seq, captured)
        rgb = frame.rgb.to_numpy()
        cfg = self.config
        sizes = dict(
            grid_rows=cfg.grid_rows,
            grid_cols=cfg.grid_cols,
            num_boundary=cfg.num_boundary,
            min_area=cfg.min_area,
        )
        started = time.perf_counter()
        if req.objects:
            masks = await self._visible_masks(rgb, req.objects, segmenter)
            names = list(masks)
            timings["segment"] = time.perf_counter() - started
            started = time.perf_counter()
            annotated = await self.ctx.run_blocking(annotate_objects, rgb, masks, names, **sizes)
        else:
            found = await segmenter.segment(rgb, names) if names else {}
            masks = {name: m.mask for name, m in found.items()}
            timings["segment"] = time.perf_counter() - started
            started = time.perf_counter()
            annotated = await self.ctx.run_blocking(
                annotate_subtask,
                rgb,
                masks,
                req.object_grasped,
                req.object_unattached,
                depth=frame.depth.to_numpy(),
                **sizes,
            )
        timings["annotate"] = time.perf_counter() - started
        self.ctx.event(
            "marks",
            f"marked {', '.join(names) or 'no objects'}: {len(annotated.markset.marks)} points",
            objects=names,
            points=len(annotated.markset.marks),
        )
        if not req.frame_rgb:
            frame = msgspec.structs.replace(frame, rgb=NO_RGB)
        return msgs.MarksReply(
            annotated_png=annotated.png,
            markset=annotated.markset,
            masks=[
                msgs.ObjectMask(
                    name=n,
                    mask=msgs.Array.from_numpy(masks[n].astype(np.uint8)),
                    box=list(annotated.boxes[n]),
                )
                for n in names
            ],
            frame=frame,
            timings=timings,
        )

    async def _visible_masks(
        self, rgb: np.ndarray, names: list[str], segmenter: Segmenter
    ) -> dict[str, np.ndarray]:
        """Masks of those of ``names`` that the segmenter finds, in the order given (one
        request; one per name when some are missing). A pixel belongs to the first object
        whose mask covers it (a part named before its whole: the drawer, then the rest of the
        cabinet); what is left too small to mark is dropped."""
        from moka_rt.runtime import RemoteError

        try:
            found = await segmenter.segment(rgb, names)
        except (ObjectNotFoundError, RemoteError):
            found = {}
            for name in names:
                try:
                    found.update(await segmenter.segment(rgb, [name]))
                except (ObjectNotFoundError, RemoteError) as exc:
                    self.ctx.log.info("not marking %r: %s", name, exc)
        masks: dict[str, np.ndarray] = {}
        taken = np.zeros(rgb.shape[:2], dtype=bool)
        for name in names:
            if name not in found:
                continue
            own = found[name].mask & ~taken
            if int(own.sum()) >= self.config.min_area:
                masks[name] = own
                taken |= own
        return masks

    async def shutdown(self) -> None:
        if getattr(self, "http_segmenter", None) is not None:
            await self.http_segmenter.aclose()
