"""The student policy: a few training steps lower the loss, a checkpoint round trip gives the
same actions, and ``moka-rt train`` trains from a LeRobot dataset and plots its loss."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest
import torch

from moka_rt.dataset import DatasetSpec, DatasetWriter
from moka_rt.policy.checkpoint import load_checkpoint, save_checkpoint
from moka_rt.policy.cli import register_train
from moka_rt.policy.data import DemonstrationSet
from moka_rt.policy.errors import CheckpointError, PolicyInputError
from moka_rt.policy.inference import PolicyRunner
from moka_rt.policy.model import PolicyConfig
from moka_rt.policy.text import encode_instruction
from moka_rt.policy.train import TrainConfig, train_policy

torch.set_num_threads(2)
CAMERAS = ("top", "wrist")
INSTRUCTIONS = ("close the drawer", "open the drawer")


def scene(x: float, instruction: int) -> dict[str, np.ndarray]:
    """A bright square at horizontal position ``x`` (0..1) on top, the task's colour on wrist."""
    top = np.zeros((48, 64, 3), np.uint8)
    left = int(4 + x * 44)
    top[16:32, left : left + 16] = 255
    wrist = np.zeros((48, 64, 3), np.uint8)
    wrist[..., instruction * 2] = 200
    return {"top": top, "wrist": wrist}


def synthetic(n: int, seed: int = 0):
    """Frames whose action depends on the image (vx), the state (vz) and the task (gripper)."""
    rng = np.random.default_rng(seed)
    xs = rng.uniform(0, 1, n)
    tasks = rng.integers(0, 2, n)
    states = rng.normal(0, 1, (n, 15)).astype(np.float32)
    actions = np.zeros((n, 7), np.float32)
    actions[:, 0] = 0.2 * (xs - 0.5)
    actions[:, 2] = -0.1 * states[:, 2]
    actions[:, 6] = np.where(tasks == 1, 0.08, 0.0)
    frames = [scene(x, t) for x, t in zip(xs, tasks, strict=True)]
    return frames, states, actions, [INSTRUCTIONS[t] for t in tasks]


def tensors(frames, states, actions, instructions, config: PolicyConfig) -> DemonstrationSet:
    from moka_rt.policy.data import preprocess_images

    images = np.stack([preprocess_images(f, config.cameras, config.image_size) for f in frames])
    text = np.stack([encode_instruction(i, config.text_dim) for i in instructions])
    return DemonstrationSet.from_arrays(images, states, text, actions)


CONFIG = PolicyConfig(cameras=CAMERAS, image_size=32, image_features=32, hidden=128)


def test_a_few_training_steps_lower_the_loss():
    data = tensors(*synthetic(256), CONFIG)
    result = train_policy(data, CONFIG, TrainConfig(steps=150, batch_size=32, shift=2))
    first = np.mean(result.losses[:10])
    last = np.mean(result.losses[-10:])
    assert last < 0.5 * first, (first, last)
    summary = result.summary()
    assert summary["steps"] == 150 and summary["seconds"] > 0


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    frames, states, actions, instructions = synthetic(64, seed=1)
    data = tensors(frames, states, actions, instructions, CONFIG)
    result = train_policy(data, CONFIG, TrainConfig(steps=20, batch_size=16))
    path = save_checkpoint(tmp_path / "p.pt", result.model, data.normalization, {"steps": 20})
    before = PolicyRunner.load(path)
    after = PolicyRunner(load_checkpoint(path))
    assert after.checkpoint.training == {"steps": 20} and after.cameras == CAMERAS
    for i in range(5):
        a = before.act(frames[i], states[i], instructions[i])
        b = after.act(frames[i], states[i], instructions[i])
        assert a.shape == (7,) and a.dtype == np.float32
        np.testing.assert_array_equal(a, b)
    with pytest.raises(PolicyInputError, match="missing \\['wrist'\\]"):
        before.act({"top": frames[0]["top"]}, states[0], instructions[0])
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad\.pt"):
        load_checkpoint(tmp_path / "bad.pt")


def test_train_command_learns_from_a_lerobot_dataset(tmp_path, capsys):
    frames, states, actions, instructions = synthetic(120, seed=2)
    root = tmp_path / "ds"
    spec = DatasetSpec(cameras=CAMERAS, width=64, height=48)
    with DatasetWriter(root, spec) as writer:
        for start in range(0, 120, 30):
            episode = writer.begin_episode(instructions[start])
            for i in range(start, start + 30):
                frame = dict(frames[i])
                frame["wrist"] = scene(0, INSTRUCTIONS.index(instructions[start]))["wrist"]
                episode.add_frame(frame, states[i], actions[i])
            episode.finish(True)
    parser = argparse.ArgumentParser()
    register_train(parser)
    out = tmp_path / "ckpt" / "student.pt"
    args = parser.parse_args(
        [
            "--dataset",
            str(root),
            "--out",
            str(out),
            "--steps",
            "60",
            "--batch",
            "16",
            "--image-size",
            "32",
        ]
    )
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "4 episodes, 120 frames" in printed and "trained 60 steps" in printed
    plot = cv2.imread(str(out.with_suffix(".loss.png")))
    assert plot is not None and plot.shape == (480, 800, 3)
    checkpoint = load_checkpoint(out)
    assert checkpoint.training["frames"] == 120
    assert checkpoint.training["final_loss"] < checkpoint.training["first_loss"]
    np.testing.assert_allclose(
        checkpoint.normalization.action_mean, actions.mean(axis=0), rtol=1e-4, atol=1e-6
    )
