"""One file per trained student: the weights, the network's config, the normalisation
statistics, how it was trained and how long its demonstrations took, saved with
``torch.save`` and loaded with ``weights_only=True`` (plain containers and tensors only, no
pickled code)."""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from moka_rt.policy.data import Normalization
from moka_rt.policy.demonstrations import DemonstratedDurations
from moka_rt.policy.errors import CheckpointError
from moka_rt.policy.model import PolicyConfig, StudentPolicy

FORMAT = "moka-rt-student-policy"
VERSION = 2
"""2: keypoint encoders, action chunks and the gripper's closed/open split (version 1 checkpoints
are from the flattened-feature student without chunks)."""


@dataclass(frozen=True)
class Checkpoint:
    """A loaded student: the network (in eval mode) and what it needs at inference."""

    model: StudentPolicy
    config: PolicyConfig
    normalization: Normalization
    training: dict[str, Any] = field(default_factory=dict)
    demonstrated: DemonstratedDurations = field(default_factory=DemonstratedDurations)
    """The longest demonstration of each subtask (empty in checkpoints written without it)."""


def save_checkpoint(
    path: Path | str,
    model: StudentPolicy,
    normalization: Normalization,
    training: dict[str, Any] | None = None,
    demonstrated: DemonstratedDurations | None = None,
) -> Path:
    """Write the checkpoint atomically (temporary file, then rename)."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": model.config.to_dict(),
        "normalization": normalization.to_dict(),
        "training": dict(training or {}),
        "demonstrated": (demonstrated or DemonstratedDurations()).to_dict(),
        "state_dict": model.state_dict(),
    }
    return _write(Path(path), payload)


def set_demonstrated(path: Path | str, demonstrated: DemonstratedDurations) -> Path:
    """Replace the demonstrated durations kept in the checkpoint at ``path`` (weights and
    everything else unchanged)."""
    path = Path(path)
    payload = _read(path)
    payload["demonstrated"] = demonstrated.to_dict()
    return _write(path, payload)


def _write(path: Path, payload: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def _read(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, OSError, EOFError, ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"{path}: not a readable torch checkpoint: {exc}") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a MOKA-RT student policy (expected format {FORMAT!r})")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')!r}; this code reads {VERSION}"
        )
    return payload


def load_checkpoint(path: Path | str) -> Checkpoint:
    path = Path(path)
    payload = _read(path)
    config = PolicyConfig.from_dict(payload["config"])
    model = StudentPolicy(config)
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return Checkpoint(
        model,
        config,
        Normalization.from_dict(payload["normalization"]),
        payload["training"],
        DemonstratedDurations.from_dict(payload.get("demonstrated", {})),
    )
