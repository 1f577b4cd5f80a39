"""Training samples from a demonstration dataset: every frame's images (resized), normalised
proprioception, hashed instruction and normalised action, held in memory as tensors."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from moka_rt.policy.errors import PolicyInputError
from moka_rt.policy.model import PolicyConfig
from moka_rt.policy.text import encode_instruction

logger = logging.getLogger(__name__)
MIN_STD = 1e-3


@dataclass(frozen=True)
class Normalization:
    """Mean and standard deviation of the state and the action (floored at ``MIN_STD``)."""

    state_mean: np.ndarray
    state_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    @classmethod
    def fit(cls, state: np.ndarray, action: np.ndarray) -> Normalization:
        return cls(
            state.mean(axis=0),
            np.maximum(state.std(axis=0), MIN_STD),
            action.mean(axis=0),
            np.maximum(action.std(axis=0), MIN_STD),
        )

    def state(self, state: np.ndarray) -> np.ndarray:
        return ((state - self.state_mean) / self.state_std).astype(np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        return ((action - self.action_mean) / self.action_std).astype(np.float32)

    def unnormalize_action(self, action: np.ndarray) -> np.ndarray:
        return (action * self.action_std + self.action_mean).astype(np.float32)

    def to_dict(self) -> dict[str, list[float]]:
        return {k: np.asarray(getattr(self, k), dtype=float).tolist() for k in self._fields()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Sequence[float]]) -> Normalization:
        return cls(*(np.asarray(data[k], dtype=np.float32) for k in cls._fields()))

    @staticmethod
    def _fields() -> tuple[str, ...]:
        return ("state_mean", "state_std", "action_mean", "action_std")


def preprocess_images(
    images: Mapping[str, np.ndarray], cameras: Sequence[str], size: int
) -> np.ndarray:
    """Camera images -> C x 3 x size x size uint8, in the policy's camera order."""
    missing = [c for c in cameras if c not in images]
    if missing:
        raise PolicyInputError(
            f"the policy needs cameras {list(cameras)}; missing {missing} (got {sorted(images)})"
        )
    out = np.empty((len(cameras), 3, size, size), dtype=np.uint8)
    for i, camera in enumerate(cameras):
        image = np.asarray(images[camera])
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise PolicyInputError(
                f"camera {camera!r}: image is {image.dtype} {image.shape}; expected uint8 HxWx3"
            )
        out[i] = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
    return out


@dataclass
class DemonstrationSet:
    """All frames of a dataset as tensors: ``images`` N x C x 3 x S x S uint8, ``state``
    N x D, ``text`` N x T, ``action`` N x 7 (state and action normalised)."""

    images: torch.Tensor
    state: torch.Tensor
    text: torch.Tensor
    action: torch.Tensor
    normalization: Normalization
    episodes: int

    def __len__(self) -> int:
        return len(self.action)

    @classmethod
    def from_dataset(cls, root, config: PolicyConfig) -> DemonstrationSet:
        """Decode every episode of the dataset at ``root`` (needs the ``dataset`` extra)."""
        from moka_rt.dataset import DatasetReader

        reader = DatasetReader(root)
        missing = [c for c in config.cameras if c not in reader.cameras]
        if missing:
            raise PolicyInputError(
                f"{root}: the dataset has cameras {list(reader.cameras)}; the policy needs "
                f"{list(config.cameras)}"
            )
        if not len(reader):
            raise PolicyInputError(f"{root}: the dataset has no episodes")
        images, states, actions, texts = [], [], [], []
        for meta in reader.episodes:
            episode = reader.episode(meta.index, cameras=config.cameras)
            frames = np.stack(
                [
                    preprocess_images(
                        {c: episode.images[c][i] for c in config.cameras},
                        config.cameras,
                        config.image_size,
                    )
                    for i in range(meta.length)
                ]
            )
            images.append(frames)
            states.append(episode.state)
            actions.append(episode.action)
            text = encode_instruction(meta.instruction, config.text_dim)
            texts.append(np.repeat(text[None], meta.length, axis=0))
        logger.info("loaded %d episodes, %d frames", len(reader), sum(len(a) for a in actions))
        return cls.from_arrays(
            np.concatenate(images),
            np.concatenate(states),
            np.concatenate(texts),
            np.concatenate(actions),
            episodes=len(reader),
        )

    @classmethod
    def from_arrays(
        cls,
        images: np.ndarray,
        state: np.ndarray,
        text: np.ndarray,
        action: np.ndarray,
        *,
        episodes: int = 1,
    ) -> DemonstrationSet:
        """From raw arrays (state and action unnormalised); the statistics are fitted here."""
        norm = Normalization.fit(state.astype(np.float64), action.astype(np.float64))
        return cls(
            images=torch.from_numpy(np.ascontiguousarray(images, dtype=np.uint8)),
            state=torch.from_numpy(norm.state(state)),
            text=torch.from_numpy(text.astype(np.float32)),
            action=torch.from_numpy(norm.action(action)),
            normalization=norm,
            episodes=episodes,
        )
