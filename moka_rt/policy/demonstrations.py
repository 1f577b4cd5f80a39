"""How long the demonstrations took: the longest runtime of each subtask per instruction, read
from a dataset's frames (each frame's subtask index, at the dataset's frame rate) and kept in
the checkpoint, so a student's evaluation can fail a subtask that runs far longer than any
demonstration of it did (:mod:`moka_rt.policy.stopping`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class DemonstratedDurations:
    """Longest demonstrated runtime (seconds) of each subtask, by episode instruction (0 for a
    subtask index no demonstration reached)."""

    longest_s: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def subtask_s(self, instruction: str, index: int) -> float | None:
        """The longest demonstration of subtask ``index`` of ``instruction`` (None: none)."""
        durations = self.longest_s.get(instruction, ())
        seconds = durations[index] if 0 <= index < len(durations) else 0.0
        return seconds or None

    def to_dict(self) -> dict[str, list[float]]:
        return {k: list(v) for k, v in self.longest_s.items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Sequence[float]]) -> DemonstratedDurations:
        return cls({str(k): tuple(float(s) for s in v) for k, v in data.items()})


def subtask_durations(subtask_index: Sequence[int] | np.ndarray, fps: float) -> tuple[float, ...]:
    """Each subtask's runtime in one episode from its frames' subtask indices: frames of
    subtask ``i`` / ``fps`` at position ``i``."""
    counts = np.bincount(np.asarray(subtask_index, dtype=np.int64))
    return tuple(float(c) / fps for c in counts)


def longest_durations(
    episodes: Iterable[tuple[str, Sequence[int] | np.ndarray]], fps: float
) -> DemonstratedDurations:
    """From ``(instruction, subtask index of every frame)`` per episode: the longest runtime of
    each subtask per instruction."""
    longest: dict[str, list[float]] = {}
    for instruction, subtask_index in episodes:
        known = longest.setdefault(instruction, [])
        for i, seconds in enumerate(subtask_durations(subtask_index, fps)):
            if i < len(known):
                known[i] = max(known[i], seconds)
            else:
                known.append(seconds)
    return DemonstratedDurations({k: tuple(v) for k, v in longest.items()})


def dataset_durations(root) -> DemonstratedDurations:
    """The longest demonstrations of the dataset at ``root`` (needs the ``dataset`` extra;
    reads the tables only, not the videos)."""
    from moka_rt.dataset import DatasetReader

    reader = DatasetReader(root)
    episodes = (reader.episode(e.index, images=False) for e in reader.episodes)
    return longest_durations(
        ((e.meta.instruction, e.subtask_index) for e in episodes), reader.spec.fps
    )
