"""Behaviour cloning of the student on the CPU: mean squared error between the predicted and
the demonstrated (normalised) action, Adam, random image shifts as augmentation."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.nn import functional

from moka_rt.policy.data import DemonstrationSet
from moka_rt.policy.model import PolicyConfig, StudentPolicy


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 2000
    batch_size: int = 64
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    shift: int = 4
    """Random image shift (pixels) as augmentation; 0 turns it off."""
    seed: int = 0
    threads: int = 2
    """torch CPU threads (the project's machines have 2 cores)."""


@dataclass
class TrainResult:
    model: StudentPolicy
    losses: list[float] = field(default_factory=list)
    """Training loss of every step."""
    seconds: float = 0.0

    def summary(self) -> dict[str, float]:
        tail = self.losses[-max(1, len(self.losses) // 20) :]
        return {
            "steps": len(self.losses),
            "first_loss": self.losses[0] if self.losses else float("nan"),
            "final_loss": float(np.mean(tail)) if tail else float("nan"),
            "seconds": self.seconds,
        }


ProgressCallback = Callable[[int, int, float], None]
"""Called as ``progress(step, steps, loss)`` after each step."""


def random_shift(images: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """Shift the whole batch's images by up to ``shift`` pixels (edge padding)."""
    if shift <= 0:
        return images
    size = images.shape[-1]
    flat = images.flatten(0, 1).float()
    padded = functional.pad(flat, (shift, shift, shift, shift), mode="replicate")
    dx, dy = torch.randint(0, 2 * shift + 1, (2,), generator=generator).tolist()
    cropped = padded[..., dy : dy + size, dx : dx + size]
    return cropped.reshape(images.shape)


def train_policy(
    data: DemonstrationSet,
    policy_config: PolicyConfig,
    config: TrainConfig = TrainConfig(),
    progress: ProgressCallback | None = None,
    model: StudentPolicy | None = None,
) -> TrainResult:
    """Train a student (a new one, or ``model``) for ``config.steps`` steps."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    model = model or StudentPolicy(policy_config)
    model.train()
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(1, config.steps))
    result = TrainResult(model)
    started = time.perf_counter()
    batch = min(config.batch_size, len(data))
    for step in range(1, config.steps + 1):
        index = torch.randint(0, len(data), (batch,), generator=generator)
        images = random_shift(data.images[index], config.shift, generator)
        predicted = model(images, data.state[index], data.text[index])
        loss = functional.mse_loss(predicted, data.action[index])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        result.losses.append(float(loss.detach()))
        if progress is not None:
            progress(step, config.steps, result.losses[-1])
    result.seconds = time.perf_counter() - started
    model.eval()
    return result
