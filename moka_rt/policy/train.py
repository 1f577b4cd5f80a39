"""Behaviour cloning of the student on the CPU: L1 between the predicted and the demonstrated
(normalised) twists of each action chunk, binary cross-entropy on the gripper's closed/open,
L1 on the opening of open frames; steps past an episode's end are masked out. AdamW with a
cosine schedule, random image shifts (DrQ) as augmentation."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.nn import functional

from moka_rt.policy.augment import random_shift
from moka_rt.policy.data import Batch, DemonstrationSet
from moka_rt.policy.model import ActionChunk, PolicyConfig, StudentPolicy


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 2000
    batch_size: int = 64
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    shift: int = 4
    """Random image shift (pixels) as augmentation; 0 turns it off."""
    gripper_weight: float = 0.5
    """Weight of the gripper's losses against the twist's."""
    max_seconds: float = 0.0
    """Stop after this much training time even before ``steps`` (0: no limit); the cosine
    learning-rate schedule follows whichever of steps and time runs out first."""
    seed: int = 0
    threads: int = 1
    """torch CPU threads. One: on a shared 2-core machine two threads spin-wait on each other
    and a step took 10-50x longer than with one (measured with the load average at 20)."""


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
            "steps_per_s": len(self.losses) / self.seconds if self.seconds > 0 else 0.0,
        }


ProgressCallback = Callable[[int, int, float], None]
"""Called as ``progress(step, steps, loss)`` after each step."""


def chunk_loss(predicted: ActionChunk, batch: Batch, gripper_weight: float = 0.5) -> torch.Tensor:
    """The masked behaviour-cloning loss of one batch (see the module docstring)."""
    valid = batch.valid
    count = valid.sum().clamp(min=1.0)
    twist = functional.l1_loss(predicted.twist, batch.twist, reduction="none").mean(-1) * valid
    closed = functional.binary_cross_entropy_with_logits(
        predicted.closed_logit, batch.closed, reduction="none"
    )
    open_valid = valid * (1.0 - batch.closed)
    opening = functional.l1_loss(predicted.opening, batch.opening, reduction="none") * open_valid
    gripper = (closed * valid).sum() / count + opening.sum() / open_valid.sum().clamp(min=1.0)
    return twist.sum() / count + gripper_weight * gripper


def _progress(step: int, steps: int, elapsed: float, max_seconds: float) -> float:
    """Fraction of the training done, by steps or, with a time limit, by time if further."""
    by_steps = step / max(1, steps)
    return max(by_steps, elapsed / max_seconds) if max_seconds > 0 else by_steps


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
    if model is None:
        model = StudentPolicy(policy_config)
        model.init_gripper_prior(float(data.closed.float().mean()))
    model.train()
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    result = TrainResult(model)
    started = time.perf_counter()
    size = min(config.batch_size, len(data))
    for step in range(1, config.steps + 1):
        elapsed = time.perf_counter() - started
        done = _progress(step - 1, config.steps, elapsed, config.max_seconds)
        if done >= 1.0:
            break
        for group in optimizer.param_groups:
            group["lr"] = config.learning_rate * 0.5 * (1.0 + math.cos(math.pi * done))
        index = torch.randint(0, len(data), (size,), generator=generator)
        batch = data.batch(index, policy_config.chunk)
        images = random_shift(batch.images, config.shift, generator)
        predicted = model(images, batch.state, batch.text, batch.subtask)
        loss = chunk_loss(predicted, batch, config.gripper_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        result.losses.append(float(loss.detach()))
        if progress is not None:
            progress(step, config.steps, result.losses[-1])
    result.seconds = time.perf_counter() - started
    model.eval()
    return result
