"""Writing demonstrations into a LeRobot v3.0 dataset, one episode at a time, atomically.

An :class:`EpisodeBuffer` encodes its camera frames to video as they are appended, into a
staging folder inside the dataset (``.staging/``). :meth:`EpisodeBuffer.finish` either drops it
(a failed episode, unless the writer keeps failures) or commits it: its video and frame files
are renamed into place, then its episode-metadata file (the commit point), then the derived
``info.json``, ``stats.json`` and ``tasks.parquet``. A writer opening a dataset repairs what an
interrupted commit left: files of an uncommitted episode are removed and the derived metadata
is rebuilt from the committed episodes, so a reader never sees half an episode.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from moka_rt.dataset import tables
from moka_rt.dataset.errors import DatasetError, DatasetFormatError, EpisodeError
from moka_rt.dataset.layout import (
    CHUNK_SIZE,
    DATA_PATH,
    EPISODES_DIR,
    EPISODES_PATH,
    INFO_PATH,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
    DatasetSpec,
    chunk_and_file,
    spec_from_info,
)
from moka_rt.dataset.stats import (
    STAT_NAMES,
    FeatureStats,
    ImageStatsAccumulator,
    aggregate,
    vector_stats,
)
from moka_rt.dataset.video import VideoEncoder

logger = logging.getLogger(__name__)
STAGING = ".staging"


@dataclass(frozen=True)
class EpisodeSummary:
    """What became of an episode."""

    kept: bool
    success: bool
    frames: int
    index: int = -1
    """Its episode index in the dataset; -1 when it was not kept."""
    reason: str = ""


class EpisodeBuffer:
    """One episode being recorded: append frames, mark subtasks, then finish or discard."""

    def __init__(
        self, writer: DatasetWriter, staging: Path, instruction: str, task_name: str, seed: int
    ) -> None:
        self._writer = writer
        self.staging = staging
        self.instruction = instruction
        self.task_name = task_name
        self.seed = seed
        spec = writer.spec
        self._spec = spec
        self._encoders = {
            camera: VideoEncoder(
                staging / f"{camera}.mp4", spec.width, spec.height, spec.fps, spec.video
            )
            for camera in spec.cameras
        }
        self._image_stats = {camera: ImageStatsAccumulator() for camera in spec.cameras}
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._subtask_of_frame: list[int] = []
        self.subtasks: list[str] = []
        self._subtask = 0
        self.open = True

    @property
    def frames(self) -> int:
        return len(self._states)

    def begin_subtask(self, index: int, instruction: str) -> None:
        """Frames appended from now on belong to subtask ``index``."""
        self._check_open()
        if index < 0:
            raise EpisodeError(f"subtask index must be >= 0, got {index}")
        self._subtask = index
        self.subtasks.append(instruction)

    def add_frame(
        self,
        images: Mapping[str, np.ndarray],
        state: Sequence[float] | np.ndarray,
        action: Sequence[float] | np.ndarray,
        subtask_index: int | None = None,
    ) -> None:
        """Append one frame: an RGB uint8 H x W x 3 image per camera (resized to the dataset's
        frame size when it differs), the proprioception vector, the 7-D action and its subtask
        (default: the one last begun)."""
        self._check_open()
        spec = self._spec
        missing = [c for c in spec.cameras if c not in images]
        if missing:
            raise EpisodeError(
                f"frame {self.frames} lacks cameras {missing}; got {sorted(images)}, "
                f"the dataset records {list(spec.cameras)}"
            )
        state = np.asarray(state, dtype=np.float32).reshape(-1)
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        for name, values, names in (
            ("state", state, spec.state_names),
            ("action", action, spec.action_names),
        ):
            if len(values) != len(names):
                raise EpisodeError(
                    f"frame {self.frames}: {name} has {len(values)} values; expected "
                    f"{len(names)} ({', '.join(names)})"
                )
        for camera in spec.cameras:
            rgb = _fit(images[camera], spec.width, spec.height, camera)
            self._encoders[camera].append(rgb)
            self._image_stats[camera].add(rgb)
        self._states.append(state)
        self._actions.append(action)
        self._subtask_of_frame.append(self._subtask if subtask_index is None else subtask_index)

    def finish(self, success: bool) -> EpisodeSummary:
        """End the episode: commit it if it succeeded (or the writer keeps failures)."""
        self._check_open()
        if not self.frames:
            return self.discard("the episode has no frames", success=success)
        if not success and not self._writer.keep_failed:
            return self.discard("the episode failed", success=False)
        for encoder in self._encoders.values():
            encoder.close()
        try:
            index = self._writer._commit(self, success)
        finally:
            self._close()
        return EpisodeSummary(kept=True, success=success, frames=self.frames, index=index)

    def discard(self, reason: str = "discarded", *, success: bool = False) -> EpisodeSummary:
        """Drop the episode and its staged files."""
        if self.open:
            for encoder in self._encoders.values():
                encoder.abort()
            self._close()
        logger.info("episode of %r not kept: %s", self.instruction, reason)
        return EpisodeSummary(kept=False, success=success, frames=self.frames, reason=reason)

    def _close(self) -> None:
        self.open = False
        shutil.rmtree(self.staging, ignore_errors=True)
        self._writer._buffer_closed(self)

    def _check_open(self) -> None:
        if not self.open:
            raise EpisodeError("the episode is already finished")

    @property
    def subtask_starts(self) -> list[int]:
        """The first frame of each subtask index that has frames, in frame order."""
        seen: dict[int, int] = {}
        for frame, subtask in enumerate(self._subtask_of_frame):
            seen.setdefault(subtask, frame)
        return list(seen.values())

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.stack(self._states),
            np.stack(self._actions),
            np.asarray(self._subtask_of_frame, dtype=np.int64),
        )

    def image_stats(self) -> dict[str, FeatureStats]:
        return {camera: acc.stats() for camera, acc in self._image_stats.items()}


def _fit(image: np.ndarray, width: int, height: int, camera: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise EpisodeError(
            f"camera {camera!r}: image is {image.dtype} {image.shape}; expected uint8 H x W x 3"
        )
    if image.shape[:2] != (height, width):
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return image


class DatasetWriter:
    """Creates a dataset at ``root`` (or opens and repairs an existing one) and adds episodes.

    One writer per dataset at a time (a lock file enforces it); use it as a context manager or
    call :meth:`close`.
    """

    def __init__(
        self, root: Path | str, spec: DatasetSpec | None = None, *, keep_failed: bool = False
    ) -> None:
        self.root = Path(root)
        self.keep_failed = keep_failed
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.root / ".lock", "w")  # noqa: SIM115 (held until close)
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise DatasetError(f"{self.root}: another writer has this dataset open") from None
        self._buffer: EpisodeBuffer | None = None
        self.tasks: list[str] = []
        self._episode_stats: list[dict[str, FeatureStats]] = []
        self.total_frames = 0
        info_path = self.root / INFO_PATH
        if info_path.exists():
            existing = spec_from_info(_load_json(info_path), str(info_path))
            if spec is not None:
                _check_compatible(existing, spec, str(info_path))
            self.spec = spec or existing
            self._recover()
        else:
            self.spec = spec or DatasetSpec()
            self._write_derived()

    # -- episodes ------------------------------------------------------------------------------

    @property
    def total_episodes(self) -> int:
        return len(self._episode_stats)

    def begin_episode(
        self, instruction: str, *, task_name: str = "", seed: int = -1
    ) -> EpisodeBuffer:
        """Start recording an episode of ``instruction`` (the LeRobot task text)."""
        if self._buffer is not None:
            raise EpisodeError(
                f"an episode of {self._buffer.instruction!r} is still open; finish or discard it"
            )
        staging = self.root / STAGING / uuid.uuid4().hex
        staging.mkdir(parents=True)
        self._buffer = EpisodeBuffer(self, staging, instruction, task_name, seed)
        return self._buffer

    def _buffer_closed(self, buffer: EpisodeBuffer) -> None:
        if self._buffer is buffer:
            self._buffer = None

    def _commit(self, buffer: EpisodeBuffer, success: bool) -> int:
        spec = self.spec
        index = self.total_episodes
        chunk, file = chunk_and_file(index)
        state, action, subtask = buffer.arrays()
        length = len(state)
        if buffer.instruction not in self.tasks:
            self.tasks.append(buffer.instruction)
            self._write_atomic(TASKS_PATH, tables.write_table, tables.tasks_table(self.tasks))
        task_index = self.tasks.index(buffer.instruction)
        data = tables.frame_table(
            state=state,
            action=action,
            subtask_index=subtask,
            episode_index=index,
            dataset_from_index=self.total_frames,
            task_index=task_index,
            fps=spec.fps,
        )
        tables.write_table(data, buffer.staging / "data.parquet")
        stats = {
            "observation.state": vector_stats(state),
            "action": vector_stats(action),
            **{f"observation.images.{c}": s for c, s in buffer.image_stats().items()},
        }
        row = self._episode_row(buffer, index, length, success, stats)
        tables.write_table(tables.episode_row_table(row), buffer.staging / "episode.parquet")
        for camera, key in zip(spec.cameras, spec.video_keys, strict=True):
            target = self._path(VIDEO_PATH, chunk, file, video_key=key)
            os.replace(buffer.staging / f"{camera}.mp4", target)
        os.replace(buffer.staging / "data.parquet", self._path(DATA_PATH, chunk, file))
        # The commit point: from here on the episode exists.
        os.replace(buffer.staging / "episode.parquet", self._path(EPISODES_PATH, chunk, file))
        self._episode_stats.append(stats)
        self.total_frames += length
        self._write_derived()
        logger.info("episode %d of %r kept: %d frames", index, buffer.instruction, length)
        return index

    def _episode_row(
        self,
        buffer: EpisodeBuffer,
        index: int,
        length: int,
        success: bool,
        stats: dict[str, FeatureStats],
    ) -> dict[str, Any]:
        chunk, file = chunk_and_file(index)
        row: dict[str, Any] = {
            "episode_index": index,
            "tasks": [buffer.instruction],
            "length": length,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": self.total_frames,
            "dataset_to_index": self.total_frames + length,
        }
        for key in self.spec.video_keys:
            row[f"videos/{key}/chunk_index"] = chunk
            row[f"videos/{key}/file_index"] = file
            row[f"videos/{key}/from_timestamp"] = 0.0
            row[f"videos/{key}/to_timestamp"] = length / self.spec.fps
        row["meta/episodes/chunk_index"] = chunk
        row["meta/episodes/file_index"] = file
        for feature, values in stats.items():
            for name, value in values.to_json().items():
                row[f"stats/{feature}/{name}"] = value
        row.update(
            {
                "moka_task": buffer.task_name,
                "moka_seed": int(buffer.seed),
                "moka_success": bool(success),
                "moka_subtasks": list(buffer.subtasks),
                "moka_subtask_starts": list(buffer.subtask_starts),
            }
        )
        return row

    # -- files ---------------------------------------------------------------------------------

    def _path(self, template: str, chunk: int, file: int, **extra: str) -> Path:
        path = self.root / template.format(chunk_index=chunk, file_index=file, **extra)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def _write_atomic(self, relative: str, write, value) -> None:
        path = self.root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        write(value, tmp)
        os.replace(tmp, path)

    def _write_derived(self) -> None:
        """Rewrite info.json and stats.json from the committed episodes."""
        info = self.spec.info(self.total_episodes, self.total_frames, len(self.tasks))
        self._write_atomic(INFO_PATH, _dump_json, info)
        stats: dict[str, Any] = {}
        if self._episode_stats:
            for feature in self._episode_stats[0]:
                stats[feature] = aggregate(s[feature] for s in self._episode_stats).to_json()
        self._write_atomic(STATS_PATH, _dump_json, stats)
        if not self.tasks:
            self._write_atomic(TASKS_PATH, tables.write_table, tables.tasks_table([]))

    def _recover(self) -> None:
        """Forget an interrupted commit and rebuild the derived metadata."""
        shutil.rmtree(self.root / STAGING, ignore_errors=True)
        rows = read_episode_rows(self.root)
        for position, row in enumerate(rows):
            if row["episode_index"] != position:
                raise DatasetFormatError(
                    f"{self.root}: episode metadata is not contiguous: found episode "
                    f"{row['episode_index']} where episode {position} was expected"
                )
            for task in row["tasks"]:
                if task not in self.tasks:
                    self.tasks.append(task)
            self._episode_stats.append(_row_stats(row))
            self.total_frames += int(row["length"])
        removed = self._remove_orphans(len(rows))
        if removed:
            logger.warning(
                "%s: removed %d file(s) of an interrupted episode commit", self.root, removed
            )
        tasks_path = self.root / TASKS_PATH
        if not tasks_path.exists() or tables.read_tasks(tasks_path) != self.tasks:
            self._write_atomic(TASKS_PATH, tables.write_table, tables.tasks_table(self.tasks))
        self._write_derived()

    def _remove_orphans(self, committed: int) -> int:
        removed = 0
        for folder, suffix in (("data", ".parquet"), ("videos", ".mp4")):
            for path in (self.root / folder).glob(f"**/chunk-*/file-*{suffix}"):
                chunk = int(path.parent.name.removeprefix("chunk-"))
                file = int(path.stem.removeprefix("file-"))
                if chunk * CHUNK_SIZE + file >= committed:
                    path.unlink()
                    removed += 1
        return removed

    def close(self) -> None:
        if self._buffer is not None:
            self._buffer.discard("the writer was closed")
        if not self._lock.closed:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_episode_rows(root: Path) -> list[dict[str, Any]]:
    """Every committed episode's metadata row, in episode order."""
    paths = sorted((root / EPISODES_DIR).glob("chunk-*/file-*.parquet"))
    rows = []
    for path in paths:
        rows.extend(tables.read_table(path).to_pylist())
    return rows


def _row_stats(row: dict[str, Any]) -> dict[str, FeatureStats]:
    features = list(dict.fromkeys(k.split("/")[1] for k in row if k.startswith("stats/")))
    return {
        feature: FeatureStats.from_json({n: row[f"stats/{feature}/{n}"] for n in STAT_NAMES})
        for feature in features
    }


def _check_compatible(existing: DatasetSpec, wanted: DatasetSpec, source: str) -> None:
    fields = ("fps", "cameras", "width", "height", "state_names", "action_names")
    different = [f for f in fields if getattr(existing, f) != getattr(wanted, f)]
    if different:
        detail = "; ".join(
            f"{f}: {getattr(existing, f)!r} on disk, {getattr(wanted, f)!r} wanted"
            for f in different
        )
        raise DatasetFormatError(f"{source}: the dataset was written with other features: {detail}")


def _dump_json(value: Any, path: Path) -> None:
    path.write_text(json.dumps(value, indent=4))


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"{path}: not valid JSON: {exc}") from None
