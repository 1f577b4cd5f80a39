"""The student policy network: camera images, proprioception, the instruction and the subtask
in, a chunk of the next ``chunk`` actions out (end-effector twist normalised, gripper as a
closed/open logit plus the opening when open).

Each camera has its own small convolutional encoder ending in a spatial softmax (Levine et al.,
"End-to-End Training of Deep Visuomotor Policies", 2016): every feature map becomes the expected
image coordinates of its activation, a keypoint, so the features say *where* things are rather
than a flattened grid of *what*, which generalises far better from a few demonstrations. The
keypoints of all cameras, the state, the hashed instruction and the one-hot subtask index are
concatenated and an MLP predicts the whole chunk at once (action chunking, Zhao et al., ACT,
2023), which inference blends over time (:mod:`moka_rt.policy.chunking`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
from torch import nn

TWIST_DIM = 6
"""The twist part of the action: ``vx, vy, vz, wx, wy, wz``; the 7th value is the gripper."""


@dataclass(frozen=True)
class PolicyConfig:
    """Shapes and sizes of a student policy."""

    cameras: tuple[str, ...] = ("top", "front", "wrist")
    image_size: int = 64
    """Images are resized to image_size x image_size."""
    state_dim: int = 15
    action_dim: int = 7
    text_dim: int = 256
    image_features: int = 32
    """Keypoints per camera (each gives an x and a y)."""
    hidden: int = 256
    chunk: int = 8
    """Actions predicted per observation (1: no chunking)."""
    max_subtasks: int = 4
    """Size of the one-hot subtask index (later subtasks share the last slot)."""
    channels: int = 32
    """Width of the convolutional encoder."""

    def __post_init__(self) -> None:
        if self.image_size % 8:
            raise ValueError(f"image_size must be a multiple of 8, got {self.image_size}")
        if not self.cameras:
            raise ValueError("a policy needs at least one camera")
        if self.action_dim != TWIST_DIM + 1:
            raise ValueError(
                f"action_dim must be {TWIST_DIM + 1} (twist + gripper), got {self.action_dim}"
            )
        if self.chunk < 1 or self.max_subtasks < 1:
            raise ValueError(
                f"chunk and max_subtasks must be at least 1, got {self.chunk}, {self.max_subtasks}"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PolicyConfig:
        return cls(**{**data, "cameras": tuple(data["cameras"])})


class ActionChunk(NamedTuple):
    """The network's output for a batch."""

    twist: torch.Tensor
    """B x chunk x 6, normalised."""
    closed_logit: torch.Tensor
    """B x chunk: > 0 means the gripper is commanded closed."""
    opening: torch.Tensor
    """B x chunk: the commanded opening when open, normalised."""


class SpatialSoftmax(nn.Module):
    """B x K x H x W feature maps -> B x 2K expected (x, y) in [-1, 1] of each map's softmax,
    with a learned temperature."""

    def __init__(self, height: int, width: int) -> None:
        super().__init__()
        ys, xs = torch.meshgrid(
            torch.linspace(-1.0, 1.0, height), torch.linspace(-1.0, 1.0, width), indexing="ij"
        )
        self.register_buffer("grid", torch.stack([xs.flatten(), ys.flatten()], dim=1))
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        batch, maps = features.shape[:2]
        logits = features.flatten(2) / self.log_temperature.exp()
        weights = torch.softmax(logits, dim=-1)
        return (weights @ self.grid).reshape(batch, maps * 2)


class KeypointEncoder(nn.Module):
    """uint8-range image (B x 3 x S x S, scaled to [-0.5, 0.5]) -> B x 2K keypoints."""

    def __init__(self, image_size: int, keypoints: int, channels: int) -> None:
        super().__init__()
        half = channels // 2
        self.conv = nn.Sequential(
            nn.Conv2d(3, half, 5, stride=2, padding=2),
            nn.GroupNorm(4, half),
            nn.ReLU(),
            nn.Conv2d(half, channels, 3, stride=2, padding=1),
            nn.GroupNorm(8, channels),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.GroupNorm(8, channels),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(channels, keypoints, 1),
        )
        side = image_size // 4
        self.softmax = SpatialSoftmax(side, side)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.softmax(self.conv(images))


class StudentPolicy(nn.Module):
    """(images B x C x 3 x S x S uint8, state B x D normalised, text B x T, subtask B int64)
    -> :class:`ActionChunk`."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        self.encoders = nn.ModuleList(
            KeypointEncoder(config.image_size, config.image_features, config.channels)
            for _ in config.cameras
        )
        self.state = nn.Linear(config.state_dim, 64)
        self.text = nn.Linear(config.text_dim + config.max_subtasks, 64)
        width = len(config.cameras) * 2 * config.image_features + 128
        self.head = nn.Sequential(
            nn.Linear(width, config.hidden),
            nn.LayerNorm(config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.chunk * (TWIST_DIM + 2)),
        )

    def init_gripper_prior(self, closed_fraction: float) -> None:
        """Start the closed logit at the log-odds of the data's share of closed frames, so an
        untrained or briefly trained student commands what the data mostly does."""
        p = min(max(closed_fraction, 1e-3), 1.0 - 1e-3)
        last = self.head[-1]
        with torch.no_grad():
            last.bias.view(self.config.chunk, TWIST_DIM + 2)[:, TWIST_DIM] = math.log(p / (1 - p))

    def forward(
        self,
        images: torch.Tensor,
        state: torch.Tensor,
        text: torch.Tensor,
        subtask: torch.Tensor | None = None,
    ) -> ActionChunk:
        batch = images.shape[0]
        pixels = images.float() / 255.0 - 0.5
        seen = [encoder(pixels[:, i]) for i, encoder in enumerate(self.encoders)]
        if subtask is None:
            subtask = torch.zeros(batch, dtype=torch.long)
        slot = subtask.clamp(0, self.config.max_subtasks - 1)
        one_hot = nn.functional.one_hot(slot, self.config.max_subtasks).float()
        task = torch.cat([text, one_hot], dim=1)
        features = torch.cat(
            [*seen, torch.relu(self.state(state)), torch.relu(self.text(task))], dim=1
        )
        out = self.head(features).reshape(batch, self.config.chunk, TWIST_DIM + 2)
        return ActionChunk(out[..., :TWIST_DIM], out[..., TWIST_DIM], out[..., TWIST_DIM + 1])
