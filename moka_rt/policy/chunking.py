"""Temporal ensembling of action chunks (Zhao et al., ACT, 2023).

At every control tick the student predicts the next K actions. The action executed at tick t
is the weighted mean of every prediction made for t: the one made at t, the one made at t-1
(its second step), ... up to t-K+1. Weights are ``exp(-decay * i)`` with ``i = 0`` the oldest
prediction, as in ACT: older predictions anchor the motion, newer ones fold in what was just
seen, and the executed actions come out smooth instead of jumping between chunks.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TemporalEnsemble:
    """Blends the overlapping chunks of consecutive ticks; :meth:`reset` between episodes."""

    def __init__(self, chunk: int, decay: float = 0.1) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be at least 1, got {chunk}")
        if decay < 0:
            raise ValueError(f"decay must be non-negative, got {decay}")
        self.chunk = chunk
        self.decay = decay
        self._chunks: deque[np.ndarray] = deque(maxlen=chunk)

    def reset(self) -> None:
        self._chunks.clear()

    def __len__(self) -> int:
        """How many predictions the next action blends."""
        return len(self._chunks)

    def push(self, chunk: np.ndarray) -> np.ndarray:
        """Add this tick's chunk (``K x A``); returns the action to execute now (``A``)."""
        chunk = np.asarray(chunk)
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk:
            raise ValueError(f"expected a chunk of {self.chunk} actions, got shape {chunk.shape}")
        self._chunks.append(chunk)
        count = len(self._chunks)
        # The oldest stored chunk predicted the current tick at its step count-1, the newest at 0.
        now = np.stack([c[count - 1 - i] for i, c in enumerate(self._chunks)])
        weights = np.exp(-self.decay * np.arange(count))
        return (weights @ now / weights.sum()).astype(chunk.dtype)
