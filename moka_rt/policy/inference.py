"""Running a trained student: ``act(images, state, instruction) -> action``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from moka_rt.policy.checkpoint import Checkpoint, load_checkpoint
from moka_rt.policy.data import preprocess_images
from moka_rt.policy.errors import PolicyInputError
from moka_rt.policy.text import encode_instruction


class PolicyRunner:
    """A loaded student, ready to act. Not thread-safe: one caller at a time."""

    def __init__(self, checkpoint: Checkpoint, threads: int = 2) -> None:
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.threads = threads
        self._text = lru_cache(maxsize=64)(
            lambda instruction: encode_instruction(instruction, self.config.text_dim)
        )

    @classmethod
    def load(cls, path: Path | str, threads: int = 2) -> PolicyRunner:
        return cls(load_checkpoint(path), threads)

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.config.cameras

    def act(
        self,
        images: Mapping[str, np.ndarray],
        state: Sequence[float] | np.ndarray,
        instruction: str,
    ) -> np.ndarray:
        """The 7-D action ``[vx, vy, vz, wx, wy, wz, gripper]`` for one observation."""
        state = np.asarray(state, dtype=np.float32).reshape(-1)
        if len(state) != self.config.state_dim:
            raise PolicyInputError(
                f"state has {len(state)} values; the policy was trained on {self.config.state_dim}"
            )
        pixels = preprocess_images(images, self.config.cameras, self.config.image_size)
        norm = self.checkpoint.normalization
        torch.set_num_threads(self.threads)
        with torch.no_grad():
            out = self.checkpoint.model(
                torch.from_numpy(pixels)[None],
                torch.from_numpy(norm.state(state))[None],
                torch.from_numpy(self._text(instruction))[None],
            )
        return norm.unnormalize_action(out[0].numpy())
