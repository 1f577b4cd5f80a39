"""The episode's top-camera video (frames at ``video_hz`` of runtime) and its files: the
episode record, the video and its key-frame strip, the self-contained report."""

from __future__ import annotations

import asyncio
from pathlib import Path

from actors.episode_requests import EpisodeRequests
from moka_rt import msgs
from moka_rt.episode.record import (
    EpisodeRecord,
    save_episode,
    write_atomic,
)
from moka_rt.runtime import CallError


class EpisodeMedia(EpisodeRequests):
    """Video capture and the episode folder's files."""

    # -- video and files -----------------------------------------------------------------------

    def _start_video(self) -> None:
        if self.cfg.video_hz > 0:
            self._video_task = asyncio.create_task(self._capture_video())

    async def _capture_video(self) -> None:
        period = 1.0 / self.cfg.video_hz
        while True:
            try:
                frame = await self.call(
                    "sim", "capture", msgs.CaptureRequest(publish=False), msgs.CameraFrame
                )
                self.video_frames.append(frame.rgb.to_numpy())
            except CallError as exc:
                self.ctx.log.debug("video frame skipped: %s", exc)
            await self.ctx.clock.sleep(period)

    async def _stop_video(self) -> None:
        if self._video_task is not None:
            self._video_task.cancel()
            await asyncio.gather(self._video_task, return_exceptions=True)
            self._video_task = None

    async def _write(self, record: EpisodeRecord, folder: Path) -> None:
        save_episode(folder, record)
        if self.video_frames and not record.video and record.duration_s:
            from moka_rt.episode.video import key_frame_strip, write_video
            from moka_rt.perception import encode_png

            record.video = await self.ctx.run_blocking(
                write_video, folder / "top.mp4", self.video_frames, self.cfg.video_hz
            )
            strip = await self.ctx.run_blocking(key_frame_strip, self.video_frames)
            write_atomic(folder / "video_strip.png", encode_png(strip))
            save_episode(folder, record)
        if self.cfg.report and record.duration_s:
            from moka_rt.episode.report import write_report

            await self.ctx.run_blocking(write_report, folder, record)
