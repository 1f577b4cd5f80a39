"""The oracle's error injection: reasoning failures at set rates, reproducibly.

Each field draws from the generator whether it is hit or not, so the fields stay independent
and a given seed always hits the same fields. Wrong keypoint: another mark of the same object;
wrong tile: a tile at least 2 tiles away (Chebyshev distance); wrong order: two neighbouring
subtasks swapped. The reply-level rate (``oracle_error_rate``: one error in that share of the
replies) draws only when it is set, so the per-field draws stay as they were without it.
"""

from __future__ import annotations

import logging
import string
from typing import Any

import numpy as np

from moka_rt.reasoning.vlm.config import VLMConfig

log = logging.getLogger(__name__)


def tile_index(name: str) -> tuple[int, int]:
    """(column, row) of a tile name, both from 0 and 1: ``b3`` -> (1, 3)."""
    return string.ascii_lowercase.index(name[0]), int(name[1:])


class ErrorInjector:
    """Per-field error injection with one generator; every field draws, hit or not."""

    def __init__(self, config: VLMConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng

    def keypoint(self, label: str, choices: list[str]) -> str:
        hit = self.rng.random() < self.config.oracle_wrong_keypoint_rate
        others = [c for c in choices if c != label]
        if not (hit and label and others):
            return label
        wrong = others[int(self.rng.integers(len(others)))]
        log.info("oracle injects a wrong keypoint: %s instead of %s", wrong, label)
        return wrong

    def tile(self, name: str, tiles: list[str]) -> str:
        hit = self.rng.random() < self.config.oracle_wrong_tile_rate
        if not (hit and name):
            return name
        far = self._far_tiles(name, tiles)
        if not far:
            return name
        wrong = far[int(self.rng.integers(len(far)))]
        log.info("oracle injects a wrong tile: %s instead of %s", wrong, name)
        return wrong

    def one_error(
        self, fields: dict[str, str], keypoints: dict[str, list[str]], tiles: list[str]
    ) -> dict[str, str]:
        """``fields`` with one error at ``oracle_error_rate``: a set keypoint field (its
        choices in ``keypoints``) or a set tile field, picked at random, made wrong."""
        rate = self.config.oracle_error_rate
        if rate <= 0.0 or self.rng.random() >= rate:
            return fields
        candidates = [
            key
            for key, value in fields.items()
            if value
            and (
                (key in keypoints and len(keypoints[key]) > 1)
                or (key.endswith("_tile") and self._far_tiles(value, tiles))
            )
        ]
        if not candidates:
            return fields
        key = candidates[int(self.rng.integers(len(candidates)))]
        value = fields[key]
        if key in keypoints:
            others = [c for c in keypoints[key] if c != value]
        else:
            others = self._far_tiles(value, tiles)
        wrong = others[int(self.rng.integers(len(others)))]
        log.info("oracle injects one error: %s %s instead of %s", key, wrong, value)
        return {**fields, key: wrong}

    @staticmethod
    def _far_tiles(name: str, tiles: list[str]) -> list[str]:
        col, row = tile_index(name)
        return [
            t for t in tiles if max(abs(tile_index(t)[0] - col), abs(tile_index(t)[1] - row)) >= 2
        ]

    def order(self, items: list[Any]) -> list[Any]:
        hit = self.rng.random() < self.config.oracle_wrong_order_rate
        if not (hit and len(items) >= 2):
            return items
        i = int(self.rng.integers(len(items) - 1))
        swapped = list(items)
        swapped[i], swapped[i + 1] = swapped[i + 1], swapped[i]
        log.info("oracle injects a wrong order: subtasks %d and %d swapped", i + 1, i + 2)
        return swapped
