"""Appending the episodes of other datasets (e.g. one per collection worker) to a dataset,
without decoding or re-encoding a frame: each episode's videos are copied and its tables
rewritten with its new episode and frame indices, then committed like a recorded episode
(atomically, one at a time)."""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moka_rt.dataset.layout import VIDEO_PATH
from moka_rt.dataset.reader import DatasetReader, EpisodeMeta
from moka_rt.dataset.stats import FeatureStats
from moka_rt.dataset.writer import STAGING, DatasetWriter, _check_compatible, _row_stats


@dataclass(frozen=True)
class _ImportedEpisode:
    """A finished episode of another dataset, staged for :meth:`DatasetWriter._commit`."""

    staging: Path
    instruction: str
    task_name: str
    seed: int
    subtasks: list[str]
    subtask_starts: list[int]
    state: np.ndarray
    action: np.ndarray
    subtask_index: np.ndarray
    images: dict[str, FeatureStats]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.state, self.action, self.subtask_index

    def image_stats(self) -> dict[str, FeatureStats]:
        return self.images


def _stage(writer: DatasetWriter, reader: DatasetReader, meta: EpisodeMeta) -> _ImportedEpisode:
    episode = reader.episode(meta.index, images=False)
    staging = writer.root / STAGING / uuid.uuid4().hex
    staging.mkdir(parents=True)
    for camera, key in zip(reader.spec.cameras, reader.spec.video_keys, strict=True):
        row = meta.row
        source = reader.root / VIDEO_PATH.format(
            video_key=key,
            chunk_index=row[f"videos/{key}/chunk_index"],
            file_index=row[f"videos/{key}/file_index"],
        )
        shutil.copyfile(source, staging / f"{camera}.mp4")
    stats = _row_stats(meta.row)
    return _ImportedEpisode(
        staging=staging,
        instruction=meta.instruction,
        task_name=meta.task_name,
        seed=meta.seed,
        subtasks=list(meta.subtasks),
        subtask_starts=list(meta.subtask_starts),
        state=episode.state,
        action=episode.action,
        subtask_index=episode.subtask_index.astype(np.int64),
        images={c: stats[f"observation.images.{c}"] for c in reader.spec.cameras},
    )


def append_datasets(
    target: Path | str,
    sources: Sequence[Path | str],
    order: Callable[[EpisodeMeta], object] | None = None,
) -> list[int]:
    """Append every episode of ``sources`` to the dataset at ``target`` (created with the
    first source's features if missing), sorted by ``order`` (default: source, then episode
    order). Returns the new episode indices. The sources are left as they are."""
    readers = [DatasetReader(s) for s in sources]
    if not readers:
        return []
    episodes = [(r, m) for r in readers for m in r.episodes]
    if order is not None:
        episodes.sort(key=lambda pair: order(pair[1]))
    indices = []
    with DatasetWriter(target, readers[0].spec) as writer:
        for reader in readers[1:]:
            _check_compatible(writer.spec, reader.spec, str(reader.root))
        for reader, meta in episodes:
            staged = _stage(writer, reader, meta)
            try:
                indices.append(writer._commit(staged, meta.success))
            finally:
                shutil.rmtree(staged.staging, ignore_errors=True)
    return indices
