"""The longest demonstration of each subtask: computed from episode metadata, kept in the
checkpoint (written with it or added to an existing one) and read back by the runner."""

from __future__ import annotations

import torch

from moka_rt.policy.checkpoint import load_checkpoint, save_checkpoint, set_demonstrated
from moka_rt.policy.data import Normalization
from moka_rt.policy.demonstrations import (
    DemonstratedDurations,
    longest_durations,
    subtask_durations,
)
from moka_rt.policy.inference import PolicyRunner
from moka_rt.policy.model import PolicyConfig, StudentPolicy


def test_subtask_durations_count_each_subtasks_frames():
    assert subtask_durations([0] * 60 + [1] * 40, 5) == (12.0, 8.0)
    assert subtask_durations([0] * 50, 5) == (10.0,)
    assert subtask_durations([1] * 10, 5) == (0.0, 2.0)


def test_the_longest_demonstration_per_instruction_and_subtask():
    durations = longest_durations(
        [
            ("Close the drawer.", [0] * 50),
            ("Close the drawer.", [0] * 101),
            ("Unplug, then close.", [0] * 20 + [1] * 40),
            ("Unplug, then close.", [0] * 30 + [1] * 10),
            ("Wipe, then sweep.", [1] * 10),
        ],
        fps=5,
    )
    assert durations.subtask_s("Close the drawer.", 0) == 20.2
    assert durations.longest_s["Unplug, then close."] == (6.0, 8.0)
    assert durations.subtask_s("Unplug, then close.", 2) is None
    assert durations.subtask_s("Wipe the table.", 0) is None
    assert durations.subtask_s("Wipe, then sweep.", 0) is None, "never demonstrated"
    assert DemonstratedDurations.from_dict(durations.to_dict()) == durations


def test_the_checkpoint_keeps_the_durations_and_can_be_given_them_later(tmp_path):
    torch.manual_seed(0)
    config = PolicyConfig(image_size=32, image_features=8, hidden=32)
    model = StudentPolicy(config)
    norm = Normalization.fit(torch.randn(10, 15).numpy(), torch.randn(10, 7).numpy())
    path = save_checkpoint(tmp_path / "s.pt", model, norm)
    assert load_checkpoint(path).demonstrated == DemonstratedDurations()
    assert PolicyRunner.load(path).demonstrated_s("Close the drawer.", 0) is None
    durations = DemonstratedDurations({"Close the drawer.": (20.2,)})
    set_demonstrated(path, durations)
    loaded = load_checkpoint(path)
    assert loaded.demonstrated == durations
    weights = loaded.model.state_dict()
    assert all(torch.equal(weights[k], v) for k, v in model.state_dict().items())
    assert PolicyRunner.load(path).demonstrated_s("Close the drawer.", 0) == 20.2
    saved = save_checkpoint(tmp_path / "t.pt", model, norm, demonstrated=durations)
    assert load_checkpoint(saved).demonstrated == durations
