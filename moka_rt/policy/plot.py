"""The training-loss curve as a PNG, drawn with OpenCV (no plotting library needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(values) < window:
        return values
    kernel = np.ones(window) / window
    return np.convolve(values, kernel, mode="valid")


def draw_loss_plot(
    losses: Sequence[float], path: Path | str, *, title: str = "training loss"
) -> Path:
    """Per-step loss (grey) and its moving average (blue) on a log scale, saved to ``path``."""
    if not losses:
        raise ValueError("no losses to plot")
    width, height, margin = 800, 480, 60
    image = np.full((height, width, 3), 255, np.uint8)
    raw = np.log10(np.maximum(np.asarray(losses, float), 1e-8))
    avg = smooth(raw, max(1, len(raw) // 50))
    low, high = float(raw.min()), float(raw.max())
    high = high if high > low else low + 1.0

    def points(values: np.ndarray, offset: int) -> np.ndarray:
        steps = np.arange(len(values)) + offset
        x = margin + steps / max(1, len(raw) - 1) * (width - 2 * margin)
        y = height - margin - (values - low) / (high - low) * (height - 2 * margin)
        return np.stack([x, y], axis=1).astype(np.int32)

    cv2.rectangle(image, (margin, margin), (width - margin, height - margin), (0, 0, 0), 1)
    cv2.polylines(image, [points(raw, 0)], False, (200, 200, 200), 1, cv2.LINE_AA)
    cv2.polylines(image, [points(avg, len(raw) - len(avg))], False, (180, 80, 0), 2, cv2.LINE_AA)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(image, title, (margin, 35), font, 0.7, (0, 0, 0), 1, cv2.LINE_AA)
    for value, y in ((high, margin), (low, height - margin)):
        label = f"{10**value:.3g}"
        cv2.putText(image, label, (5, y + 5), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        image,
        f"step {len(raw)}",
        (width - margin - 60, height - margin + 20),
        font,
        0.4,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    cv2.putText(
        image,
        f"last {np.mean(losses[-max(1, len(losses) // 20) :]):.4g}",
        (margin, height - 20),
        font,
        0.5,
        (180, 80, 0),
        1,
        cv2.LINE_AA,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write the loss plot to {path}")
    return path
