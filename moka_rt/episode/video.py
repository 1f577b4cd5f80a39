"""The episode's top-camera video (MPEG-4 through OpenCV) and a strip of its key frames."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float) -> str:
    """Write RGB ``frames`` to ``path``; the file's name, or "" when there is nothing to write."""
    if not frames:
        return ""
    height, width = frames[0].shape[:2]
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    writer = cv2.VideoWriter(
        str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), max(fps, 1.0), (width, height)
    )
    if not writer.isOpened():
        return ""
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    tmp.replace(path)
    return path.name


def key_frame_strip(frames: Sequence[np.ndarray], count: int = 6, width: int = 240) -> np.ndarray:
    """``count`` evenly spaced frames side by side, each scaled to ``width`` pixels."""
    picks = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    tiles = []
    for i in picks:
        frame = frames[i]
        scale = width / frame.shape[1]
        tiles.append(
            cv2.resize(frame, (width, round(frame.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        )
    return np.concatenate(tiles, axis=1)
