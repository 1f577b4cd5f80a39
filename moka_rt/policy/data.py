"""Training samples from a demonstration dataset: every frame's images (resized), normalised
proprioception, hashed instruction, subtask index and normalised action, held in memory as
tensors, with the chunks of future actions cut per batch (never across an episode's end)."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
import torch

from moka_rt.policy.errors import PolicyInputError
from moka_rt.policy.model import TWIST_DIM, PolicyConfig
from moka_rt.policy.text import encode_instruction

logger = logging.getLogger(__name__)
MIN_STD = 1e-3
CLOSED_BELOW_M = 0.01
"""A gripper command narrower than this (m) counts as "closed"."""


@dataclass(frozen=True)
class Normalization:
    """Mean and standard deviation of the state and the action (floored at ``MIN_STD``), and
    the gripper's closed/open split: commands below ``closed_below`` are closed, commanded as
    ``closed_value``; open commands are normalised with the action's last mean and std (fitted
    on open frames only)."""

    state_mean: np.ndarray
    state_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray
    closed_below: float = CLOSED_BELOW_M
    closed_value: float = 0.0

    @classmethod
    def fit(
        cls, state: np.ndarray, action: np.ndarray, closed_below: float = CLOSED_BELOW_M
    ) -> Normalization:
        mean, std = action.mean(axis=0), action.std(axis=0)
        gripper = action[:, TWIST_DIM]
        closed = gripper < closed_below
        if (~closed).any():
            mean[TWIST_DIM], std[TWIST_DIM] = gripper[~closed].mean(), gripper[~closed].std()
        return cls(
            state.mean(axis=0),
            np.maximum(state.std(axis=0), MIN_STD),
            mean,
            np.maximum(std, MIN_STD),
            float(closed_below),
            float(gripper[closed].mean()) if closed.any() else 0.0,
        )

    def state(self, state: np.ndarray) -> np.ndarray:
        return ((state - self.state_mean) / self.state_std).astype(np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        return ((action - self.action_mean) / self.action_std).astype(np.float32)

    def closed(self, action: np.ndarray) -> np.ndarray:
        """Whether each (unnormalised) action commands the gripper closed."""
        return np.asarray(action)[..., TWIST_DIM] < self.closed_below

    def unnormalize_action(self, action: np.ndarray) -> np.ndarray:
        return (action * self.action_std + self.action_mean).astype(np.float32)

    def to_dict(self) -> dict[str, list[float] | float]:
        arrays = {k: np.asarray(getattr(self, k), dtype=float).tolist() for k in _ARRAYS}
        return {**arrays, "closed_below": self.closed_below, "closed_value": self.closed_value}

    @classmethod
    def from_dict(cls, data: Mapping[str, Sequence[float] | float]) -> Normalization:
        arrays = (np.asarray(data[k], dtype=np.float32) for k in _ARRAYS)
        return cls(
            *arrays,
            float(data.get("closed_below", CLOSED_BELOW_M)),
            float(data.get("closed_value", 0.0)),
        )


_ARRAYS = ("state_mean", "state_std", "action_mean", "action_std")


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


def idle_frames(
    action: np.ndarray,
    gripper_width: np.ndarray,
    *,
    still_twist: float = 0.01,
    still_width_m: float = 5e-4,
) -> np.ndarray:
    """Frames of one episode where nothing is commanded: the twist is below ``still_twist``
    (m/s and rad/s), the gripper command is the previous frame's and the fingers do not move
    before the next frame. A demonstration waits like this while MOKA perceives and reasons;
    a student trained on it learns to wait forever in the same pose (its observations there are
    identical), so these frames are left out of training."""
    still = np.linalg.norm(action[:, :TWIST_DIM], axis=1) < still_twist
    command_changes = np.r_[False, np.abs(np.diff(action[:, TWIST_DIM])) > 1e-4]
    fingers_move = np.r_[np.abs(np.diff(gripper_width)) > still_width_m, False]
    return still & ~command_changes & ~fingers_move


class Batch(NamedTuple):
    """Observations of B frames and the chunks of actions that follow each."""

    images: torch.Tensor
    state: torch.Tensor
    text: torch.Tensor
    subtask: torch.Tensor
    twist: torch.Tensor
    """B x K x 6, normalised."""
    closed: torch.Tensor
    """B x K float, 1 where the gripper is commanded closed."""
    opening: torch.Tensor
    """B x K, normalised."""
    valid: torch.Tensor
    """B x K float, 0 past the episode's last frame."""


@dataclass
class DemonstrationSet:
    """All frames of a dataset as tensors: ``images`` N x C x 3 x S x S uint8, ``state``
    N x D, ``text`` N x T, ``subtask`` N, ``action`` N x 7 (state and action normalised),
    ``closed`` N, and ``episode_end`` N (the index one past the frame's episode)."""

    images: torch.Tensor
    state: torch.Tensor
    text: torch.Tensor
    subtask: torch.Tensor
    action: torch.Tensor
    closed: torch.Tensor
    episode_end: torch.Tensor
    normalization: Normalization
    episodes: int

    def __len__(self) -> int:
        return len(self.action)

    def batch(self, index: torch.Tensor, chunk: int) -> Batch:
        """Frames ``index`` with the ``chunk`` actions from each on (padding masked out)."""
        steps = index[:, None] + torch.arange(chunk)[None]
        end = self.episode_end[index][:, None]
        valid = steps < end
        steps = torch.minimum(steps, end - 1)
        action = self.action[steps]
        return Batch(
            images=self.images[index],
            state=self.state[index],
            text=self.text[index],
            subtask=self.subtask[index],
            twist=action[..., :TWIST_DIM],
            closed=self.closed[steps].float(),
            opening=action[..., TWIST_DIM],
            valid=valid.float(),
        )

    @classmethod
    def from_dataset(
        cls, root, config: PolicyConfig, *, drop_idle: bool = True
    ) -> DemonstrationSet:
        """Decode every episode of the dataset at ``root`` (needs the ``dataset`` extra),
        without its :func:`idle_frames` unless ``drop_idle`` is false."""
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
        width = reader.spec.state_names.index("gripper_width")
        images, states, actions, texts, subtasks, episode = [], [], [], [], [], []
        for meta in reader.episodes:
            recorded = reader.episode(meta.index, cameras=config.cameras)
            keep = np.ones(meta.length, dtype=bool)
            if drop_idle:
                keep = ~idle_frames(recorded.action, recorded.state[:, width])
            rows = np.flatnonzero(keep)
            frames = np.stack(
                [
                    preprocess_images(
                        {c: recorded.images[c][i] for c in config.cameras},
                        config.cameras,
                        config.image_size,
                    )
                    for i in rows
                ]
            )
            images.append(frames)
            states.append(recorded.state[rows])
            actions.append(recorded.action[rows])
            subtasks.append(recorded.subtask_index[rows])
            episode.append(np.full(len(rows), meta.index))
            text = encode_instruction(meta.instruction, config.text_dim)
            texts.append(np.repeat(text[None], len(rows), axis=0))
        logger.info(
            "loaded %d episodes: %d frames, %d of them kept (idle frames left out: %s)",
            len(reader),
            sum(e.length for e in reader.episodes),
            sum(len(a) for a in actions),
            drop_idle,
        )
        return cls.from_arrays(
            np.concatenate(images),
            np.concatenate(states),
            np.concatenate(texts),
            np.concatenate(actions),
            subtask=np.concatenate(subtasks),
            episode=np.concatenate(episode),
        )

    @classmethod
    def from_arrays(
        cls,
        images: np.ndarray,
        state: np.ndarray,
        text: np.ndarray,
        action: np.ndarray,
        *,
        subtask: np.ndarray | None = None,
        episode: np.ndarray | None = None,
        episodes: int | None = None,
    ) -> DemonstrationSet:
        """From raw arrays in time order (state and action unnormalised; the statistics are
        fitted here). ``episode`` labels each frame's episode (consecutive frames of one
        episode; default: all one episode), ``subtask`` its subtask index (default 0)."""
        n = len(action)
        episode = np.zeros(n, dtype=np.int64) if episode is None else np.asarray(episode)
        subtask = np.zeros(n, dtype=np.int64) if subtask is None else np.asarray(subtask)
        if not len(episode) == len(subtask) == len(state) == len(images) == len(text) == n:
            raise PolicyInputError(
                f"arrays of different lengths: images {len(images)}, state {len(state)}, "
                f"text {len(text)}, action {n}, subtask {len(subtask)}, episode {len(episode)}"
            )
        starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
        ends = np.r_[starts[1:], n]
        episode_end = np.repeat(ends, ends - starts)
        norm = Normalization.fit(state.astype(np.float64), action.astype(np.float64))
        return cls(
            images=torch.from_numpy(np.ascontiguousarray(images, dtype=np.uint8)),
            state=torch.from_numpy(norm.state(state)),
            text=torch.from_numpy(text.astype(np.float32)),
            subtask=torch.from_numpy(subtask.astype(np.int64)),
            action=torch.from_numpy(norm.action(action)),
            closed=torch.from_numpy(norm.closed(action)),
            episode_end=torch.from_numpy(episode_end.astype(np.int64)),
            normalization=norm,
            episodes=len(starts) if episodes is None else episodes,
        )
