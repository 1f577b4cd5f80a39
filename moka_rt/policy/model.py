"""The student policy network: camera images, proprioception and the instruction in, the 7-D
action (end-effector twist and gripper opening, normalised) out.

Each camera's downscaled image goes through one small convolutional encoder (weights shared
between cameras; the features are concatenated in camera order, so each keeps its place), the
state and the hashed instruction through a linear layer each, and an MLP maps the lot to the
action.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class PolicyConfig:
    """Shapes and sizes of a student policy."""

    cameras: tuple[str, ...] = ("top", "front", "wrist")
    image_size: int = 64
    """Images are resized to image_size x image_size."""
    state_dim: int = 15
    action_dim: int = 7
    text_dim: int = 256
    image_features: int = 64
    hidden: int = 256

    def __post_init__(self) -> None:
        if self.image_size % 16:
            raise ValueError(f"image_size must be a multiple of 16, got {self.image_size}")
        if not self.cameras:
            raise ValueError("a policy needs at least one camera")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PolicyConfig:
        return cls(**{**data, "cameras": tuple(data["cameras"])})


class ImageEncoder(nn.Module):
    """uint8-range image (B x 3 x S x S, scaled to [-0.5, 0.5]) -> feature vector."""

    def __init__(self, image_size: int, features: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(3, 32, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        side = image_size // 16
        self.project = nn.Linear(64 * side * side, features)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.project(self.conv(images).flatten(1)))


class StudentPolicy(nn.Module):
    """(images B x C x 3 x S x S uint8, state B x D normalised, text B x T) -> action B x 7
    (normalised)."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = ImageEncoder(config.image_size, config.image_features)
        self.state = nn.Linear(config.state_dim, 64)
        self.text = nn.Linear(config.text_dim, 64)
        width = len(config.cameras) * config.image_features + 128
        self.head = nn.Sequential(
            nn.Linear(width, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.action_dim),
        )

    def forward(
        self, images: torch.Tensor, state: torch.Tensor, text: torch.Tensor
    ) -> torch.Tensor:
        batch, cameras = images.shape[:2]
        pixels = images.flatten(0, 1).float() / 255.0 - 0.5
        seen = self.encoder(pixels).reshape(batch, cameras * self.config.image_features)
        features = torch.cat(
            [seen, torch.relu(self.state(state)), torch.relu(self.text(text))], dim=1
        )
        return self.head(features)
