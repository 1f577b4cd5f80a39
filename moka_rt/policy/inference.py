"""Running a trained student: ``act(images, state, instruction, subtask) -> action``, one call
per control tick, with the predicted chunks blended over ticks (temporal ensembling);
``reset()`` when a new subtask or episode starts."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from moka_rt.policy.checkpoint import Checkpoint, load_checkpoint
from moka_rt.policy.chunking import TemporalEnsemble
from moka_rt.policy.data import preprocess_images
from moka_rt.policy.errors import PolicyInputError
from moka_rt.policy.model import TWIST_DIM
from moka_rt.policy.text import encode_instruction

DEFAULT_DECAY = 0.1
"""Ensembling weight decay per tick of a prediction's age (ACT's ``m``, at the 5 Hz rate)."""


class PolicyRunner:
    """A loaded student, ready to act. Not thread-safe: one caller at a time."""

    def __init__(
        self, checkpoint: Checkpoint, threads: int = 1, decay: float = DEFAULT_DECAY
    ) -> None:
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.threads = threads
        self.ensemble = TemporalEnsemble(self.config.chunk, decay)
        self._text = lru_cache(maxsize=64)(
            lambda instruction: encode_instruction(instruction, self.config.text_dim)
        )

    @classmethod
    def load(cls, path: Path | str, threads: int = 1, decay: float = DEFAULT_DECAY) -> PolicyRunner:
        return cls(load_checkpoint(path), threads, decay)

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.config.cameras

    def demonstrated_s(self, instruction: str, subtask: int) -> float | None:
        """The longest demonstration of this subtask in the student's dataset (None: unknown,
        e.g. a checkpoint written before the durations were kept)."""
        return self.checkpoint.demonstrated.subtask_s(instruction, subtask)

    def reset(self) -> None:
        """Forget the chunks of earlier ticks (a new subtask or episode starts)."""
        self.ensemble.reset()

    def predict_chunk(
        self,
        images: Mapping[str, np.ndarray],
        state: Sequence[float] | np.ndarray,
        instruction: str,
        subtask: int = 0,
    ) -> np.ndarray:
        """The next ``chunk`` actions, K x 8 (unnormalised twist, gripper opening if open,
        probability that the gripper is commanded closed)."""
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
                torch.tensor([subtask], dtype=torch.long),
            )
        raw = torch.cat([out.twist[0], out.opening[0, :, None]], dim=1).numpy()
        actions = norm.unnormalize_action(raw)
        closed = torch.sigmoid(out.closed_logit[0]).numpy()[:, None]
        return np.concatenate([actions, closed], axis=1).astype(np.float32)

    def act(
        self,
        images: Mapping[str, np.ndarray],
        state: Sequence[float] | np.ndarray,
        instruction: str,
        subtask: int = 0,
    ) -> np.ndarray:
        """The 7-D action ``[vx, vy, vz, wx, wy, wz, gripper]`` to execute at this tick."""
        blended = self.ensemble.push(self.predict_chunk(images, state, instruction, subtask))
        closed = blended[TWIST_DIM + 1] > 0.5
        gripper = self.checkpoint.normalization.closed_value if closed else blended[TWIST_DIM]
        return np.asarray([*blended[:TWIST_DIM], gripper], dtype=np.float32)
