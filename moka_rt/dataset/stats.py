"""Feature statistics (min, max, mean, std, count) per episode, and their aggregate over a
dataset, in LeRobot's form: vectors per dimension, images per channel with shape (3, 1, 1) in
[0, 1] units."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

STAT_NAMES = ("min", "max", "mean", "std", "count")


@dataclass(frozen=True)
class FeatureStats:
    """Statistics of one feature over ``count`` frames (arrays of the feature's stat shape)."""

    min: np.ndarray
    max: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: int

    def to_json(self) -> dict[str, list | list[int]]:
        return {
            "min": self.min.tolist(),
            "max": self.max.tolist(),
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "count": [int(self.count)],
        }

    @classmethod
    def from_json(cls, data: dict) -> FeatureStats:
        return cls(
            min=np.asarray(data["min"], dtype=float),
            max=np.asarray(data["max"], dtype=float),
            mean=np.asarray(data["mean"], dtype=float),
            std=np.asarray(data["std"], dtype=float),
            count=int(np.asarray(data["count"]).reshape(-1)[0]),
        )


def vector_stats(values: np.ndarray) -> FeatureStats:
    """Statistics of a T x D array over its frames."""
    values = np.asarray(values, dtype=float)
    return FeatureStats(
        values.min(axis=0), values.max(axis=0), values.mean(axis=0), values.std(axis=0), len(values)
    )


class ImageStatsAccumulator:
    """Per-channel statistics of RGB uint8 frames, accumulated one frame at a time."""

    def __init__(self) -> None:
        self.count = 0
        self._sum = np.zeros(3)
        self._sum_sq = np.zeros(3)
        self._min = np.full(3, np.inf)
        self._max = np.full(3, -np.inf)

    def add(self, rgb: np.ndarray) -> None:
        pixels = rgb.reshape(-1, 3).astype(np.float64) / 255.0
        # Stats of the frame's per-channel means and second moments: exact for the pooled mean
        # and variance since every frame has the same number of pixels.
        self._sum += pixels.mean(axis=0)
        self._sum_sq += (pixels**2).mean(axis=0)
        self._min = np.minimum(self._min, pixels.min(axis=0))
        self._max = np.maximum(self._max, pixels.max(axis=0))
        self.count += 1

    def stats(self) -> FeatureStats:
        if self.count == 0:
            raise ValueError("no frames were added")
        mean = self._sum / self.count
        std = np.sqrt(np.maximum(self._sum_sq / self.count - mean**2, 0.0))
        shape = (3, 1, 1)
        return FeatureStats(
            self._min.reshape(shape),
            self._max.reshape(shape),
            mean.reshape(shape),
            std.reshape(shape),
            self.count,
        )


def aggregate(parts: Iterable[FeatureStats]) -> FeatureStats:
    """Pooled statistics of several episodes' statistics of one feature."""
    parts = list(parts)
    if not parts:
        raise ValueError("no statistics to aggregate")
    counts = np.array([p.count for p in parts], dtype=float)
    total = counts.sum()
    weights = counts.reshape((-1,) + (1,) * parts[0].mean.ndim) / total
    means = np.stack([p.mean for p in parts])
    mean = (weights * means).sum(axis=0)
    second = (weights * (np.stack([p.std for p in parts]) ** 2 + means**2)).sum(axis=0)
    return FeatureStats(
        np.min(np.stack([p.min for p in parts]), axis=0),
        np.max(np.stack([p.max for p in parts]), axis=0),
        mean,
        np.sqrt(np.maximum(second - mean**2, 0.0)),
        int(total),
    )
