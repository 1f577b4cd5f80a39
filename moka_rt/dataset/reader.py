"""Reading a LeRobot v3.0 dataset back: episode metadata, and per episode the frames of every
camera aligned with the proprioception, actions and subtask indices row by row."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moka_rt.dataset import tables
from moka_rt.dataset.errors import DatasetFormatError
from moka_rt.dataset.layout import (
    DATA_PATH,
    INFO_PATH,
    STATS_PATH,
    SUBTASK_KEY,
    TASKS_PATH,
    VIDEO_PATH,
    DatasetSpec,
    spec_from_info,
)
from moka_rt.dataset.stats import FeatureStats
from moka_rt.dataset.video import decode_video
from moka_rt.dataset.writer import _load_json, read_episode_rows


@dataclass(frozen=True)
class EpisodeMeta:
    """One episode's metadata row."""

    index: int
    length: int
    instruction: str
    task_name: str
    seed: int
    success: bool
    subtasks: tuple[str, ...]
    subtask_starts: tuple[int, ...]
    row: dict[str, Any] = field(repr=False)


@dataclass(frozen=True)
class Episode:
    """One episode's frames: row ``i`` of every array belongs to frame ``i``."""

    meta: EpisodeMeta
    timestamp: np.ndarray
    """Seconds from the episode's start (``frame_index / fps``)."""
    state: np.ndarray
    """T x len(STATE_NAMES) float32."""
    action: np.ndarray
    """T x 7 float32."""
    subtask_index: np.ndarray
    task_index: int
    images: dict[str, np.ndarray]
    """Camera -> T x H x W x 3 uint8 (empty when read without images)."""


class DatasetReader:
    """Opens a dataset written by :class:`moka_rt.dataset.DatasetWriter` (or by LeRobot, for
    the features this project uses)."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        info_path = self.root / INFO_PATH
        if not info_path.exists():
            raise DatasetFormatError(f"{self.root}: no {INFO_PATH}; is this a LeRobot dataset?")
        self.info: dict[str, Any] = _load_json(info_path)
        self.spec: DatasetSpec = spec_from_info(self.info, str(info_path))
        self.tasks = tables.read_tasks(self.root / TASKS_PATH)
        self.episodes = [_meta(row) for row in read_episode_rows(self.root)]
        self._check_totals()
        stats_path = self.root / STATS_PATH
        raw_stats = _load_json(stats_path) if stats_path.exists() else {}
        self.stats = {k: FeatureStats.from_json(v) for k, v in raw_stats.items()}

    def _check_totals(self) -> None:
        frames = sum(e.length for e in self.episodes)
        expected = (self.info["total_episodes"], self.info["total_frames"])
        if (len(self.episodes), frames) != expected:
            raise DatasetFormatError(
                f"{self.root}: info.json counts {expected[0]} episodes and {expected[1]} frames; "
                f"the episode metadata has {len(self.episodes)} and {frames}"
            )

    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.spec.cameras

    def episode(
        self, index: int, *, images: bool = True, cameras: tuple[str, ...] | None = None
    ) -> Episode:
        """Episode ``index`` with its frames decoded (``images=False`` skips the videos)."""
        if not 0 <= index < len(self.episodes):
            raise IndexError(f"episode {index} out of range: the dataset has {len(self.episodes)}")
        meta = self.episodes[index]
        row = meta.row
        path = self.root / DATA_PATH.format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        table = tables.read_table(path)
        episode_col = table.column("episode_index").to_numpy()
        rows = np.flatnonzero(episode_col == index)
        if len(rows) != meta.length:
            raise DatasetFormatError(
                f"{path}: {len(rows)} rows of episode {index}; its metadata says {meta.length}"
            )
        table = table.take(rows)
        frame_index = table.column("frame_index").to_numpy()
        if not np.array_equal(frame_index, np.arange(meta.length)):
            raise DatasetFormatError(
                f"{path}: frame_index of episode {index} is not 0..{meta.length - 1}"
            )
        task_index = int(table.column("task_index").to_numpy()[0])
        decoded: dict[str, np.ndarray] = {}
        if images:
            for camera in cameras or self.spec.cameras:
                decoded[camera] = self._frames(meta, camera)
        return Episode(
            meta=meta,
            timestamp=table.column("timestamp").to_numpy().astype(np.float64),
            state=tables.read_vector(table, "observation.state", str(path)),
            action=tables.read_vector(table, "action", str(path)),
            subtask_index=(
                table.column(SUBTASK_KEY).to_numpy()
                if SUBTASK_KEY in table.column_names
                else np.zeros(meta.length, dtype=np.int64)
            ),
            task_index=task_index,
            images=decoded,
        )

    def _frames(self, meta: EpisodeMeta, camera: str) -> np.ndarray:
        key = f"observation.images.{camera}"
        row = meta.row
        if f"videos/{key}/chunk_index" not in row:
            raise DatasetFormatError(
                f"{self.root}: episode {meta.index} has no video of camera {camera!r}; "
                f"cameras: {list(self.spec.cameras)}"
            )
        path = self.root / VIDEO_PATH.format(
            video_key=key,
            chunk_index=row[f"videos/{key}/chunk_index"],
            file_index=row[f"videos/{key}/file_index"],
        )
        if not path.exists():
            raise DatasetFormatError(f"{path}: missing video of episode {meta.index}")
        frames = decode_video(path, float(row[f"videos/{key}/from_timestamp"]), meta.length)
        if len(frames) != meta.length:
            raise DatasetFormatError(
                f"{path}: {len(frames)} frames for episode {meta.index}; expected {meta.length}"
            )
        return frames


def _meta(row: dict[str, Any]) -> EpisodeMeta:
    tasks = row.get("tasks") or [""]
    return EpisodeMeta(
        index=int(row["episode_index"]),
        length=int(row["length"]),
        instruction=tasks[0],
        task_name=row.get("moka_task", ""),
        seed=int(row.get("moka_seed", -1)),
        success=bool(row.get("moka_success", True)),
        subtasks=tuple(row.get("moka_subtasks") or ()),
        subtask_starts=tuple(row.get("moka_subtask_starts") or ()),
        row=row,
    )
