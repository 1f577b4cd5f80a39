"""MP4 video of one camera's frames, encoded and decoded with PyAV (FFmpeg's libraries).

Frames are RGB uint8 H x W x 3; frame ``i`` has presentation time ``i / fps`` exactly, which is
how LeRobot's readers find a frame from a ``timestamp``. H.264 (``libx264``, yuv420p) is the
default: every FFmpeg build decodes it, and PyAV's bundled FFmpeg encodes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moka_rt.dataset.errors import EpisodeError, MissingDependencyError


def _av():
    try:
        import av
    except ImportError:
        raise MissingDependencyError(
            "writing or reading videos needs PyAV: pip install 'moka-rt[dataset]'"
        ) from None
    return av


@dataclass(frozen=True)
class VideoSettings:
    """How a camera's frames are encoded."""

    codec: str = "libx264"
    """An FFmpeg encoder PyAV has: ``libx264`` (h264), ``libsvtav1`` (av1), ``libvpx-vp9``."""
    crf: int = 23
    """Constant rate factor: lower is better quality and bigger files."""
    gop: int = 2
    """Keyframe interval: small keeps random access by timestamp cheap (LeRobot uses 2)."""
    preset: str = "veryfast"
    pix_fmt: str = "yuv420p"

    def options(self) -> dict[str, str]:
        options = {"crf": str(self.crf), "g": str(self.gop)}
        if self.codec == "libx264":
            options["preset"] = self.preset
        return options

    @property
    def codec_name(self) -> str:
        """The codec as LeRobot's ``video.codec`` names it."""
        return {"libx264": "h264", "libsvtav1": "av1", "libvpx-vp9": "vp9"}.get(
            self.codec, self.codec
        )


class VideoEncoder:
    """Encodes frames to an MP4 file as they are appended."""

    def __init__(
        self, path: Path, width: int, height: int, fps: int, settings: VideoSettings
    ) -> None:
        if width % 2 or height % 2:
            raise EpisodeError(f"video frames need an even width and height, got {width}x{height}")
        av = _av()
        if settings.codec not in av.codecs_available:
            raise MissingDependencyError(
                f"this FFmpeg build has no encoder {settings.codec!r}; try 'libx264'"
            )
        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        self._container = av.open(str(self.path), "w")
        self._stream = self._container.add_stream(settings.codec, rate=fps)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = settings.pix_fmt
        self._stream.options = settings.options()
        self._frame_type = av.VideoFrame

    def append(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise EpisodeError(
                f"frame for {self.path.name} is {rgb.dtype} {rgb.shape}; "
                f"expected uint8 {(self.height, self.width, 3)}"
            )
        frame = self._frame_type.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        self._container.mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> int:
        """Flush and close the file; returns the number of frames written."""
        if self._container is not None:
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._container = None
        return self.frames

    def abort(self) -> None:
        """Close without caring about the file (it is about to be deleted)."""
        if self._container is not None:
            self._container.close()
            self._container = None


def decode_video(path: Path, start_s: float = 0.0, count: int | None = None) -> np.ndarray:
    """Frames (T x H x W x 3 uint8) of an MP4 from time ``start_s`` on (``count`` of them, or
    all)."""
    av = _av()
    frames: list[np.ndarray] = []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            if frame.time is not None and frame.time < start_s - 1e-4:
                continue
            frames.append(frame.to_ndarray(format="rgb24"))
            if count is not None and len(frames) == count:
                break
    if not frames:
        raise EpisodeError(f"{path}: no video frames at or after {start_s:.3f} s")
    return np.stack(frames)
