"""The student policy: the keypoint encoder finds what it should, chunks are cut and masked at
episode ends and blended over ticks, random shifts move every image on its own, a few training
steps lower the loss, a checkpoint round trip gives the same actions, and ``moka-rt train``
trains from a LeRobot dataset and plots its loss."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest
import torch

from moka_rt.dataset import DatasetSpec, DatasetWriter
from moka_rt.policy.augment import random_shift
from moka_rt.policy.checkpoint import load_checkpoint, save_checkpoint, set_demonstrated
from moka_rt.policy.chunking import TemporalEnsemble
from moka_rt.policy.cli import register_train
from moka_rt.policy.data import DemonstrationSet, Normalization, idle_frames, preprocess_images
from moka_rt.policy.demonstrations import DemonstratedDurations
from moka_rt.policy.errors import CheckpointError, PolicyInputError
from moka_rt.policy.inference import PolicyRunner
from moka_rt.policy.model import PolicyConfig, SpatialSoftmax, StudentPolicy
from moka_rt.policy.text import encode_instruction
from moka_rt.policy.train import TrainConfig, chunk_loss, train_policy

torch.set_num_threads(1)
CAMERAS = ("top", "wrist")
INSTRUCTIONS = ("close the drawer", "open the drawer")
LENGTH = 16
OPEN = 0.08


def scene(x: float, instruction: int) -> dict[str, np.ndarray]:
    """A bright square at horizontal position ``x`` (0..1) on top, the task's colour on wrist."""
    top = np.zeros((48, 64, 3), np.uint8)
    left = int(4 + x * 44)
    top[16:32, left : left + 16] = 255
    wrist = np.zeros((48, 64, 3), np.uint8)
    wrist[..., instruction * 2] = 200
    return {"top": top, "wrist": wrist}


def synthetic(episodes: int, seed: int = 0):
    """Episodes of LENGTH frames: vx follows the square on the image, vz the state, the gripper
    the task (closed for "close", open for "open"), the last axis the subtask (second half)."""
    rng = np.random.default_rng(seed)
    frames, states, actions, instructions, subtasks = [], [], [], [], []
    for _ in range(episodes):
        x, task = rng.uniform(0, 1), int(rng.integers(0, 2))
        state = rng.normal(0, 1, 15).astype(np.float32)
        for t in range(LENGTH):
            subtask = int(t >= LENGTH // 2)
            action = np.zeros(7, np.float32)
            action[0] = 0.2 * (x - 0.5)
            action[2] = -0.1 * state[2]
            action[5] = 0.3 * subtask
            action[6] = OPEN if task == 1 else 0.0
            frames.append(scene(x, task))
            states.append(state)
            actions.append(action)
            instructions.append(INSTRUCTIONS[task])
            subtasks.append(subtask)
    return frames, np.stack(states), np.stack(actions), instructions, np.array(subtasks)


def tensors(frames, states, actions, instructions, subtasks, config) -> DemonstrationSet:
    images = np.stack([preprocess_images(f, config.cameras, config.image_size) for f in frames])
    text = np.stack([encode_instruction(i, config.text_dim) for i in instructions])
    episode = np.arange(len(actions)) // LENGTH
    return DemonstrationSet.from_arrays(
        images, states, text, actions, subtask=subtasks, episode=episode
    )


CONFIG = PolicyConfig(cameras=CAMERAS, image_size=32, image_features=8, hidden=128, chunk=4)


def test_spatial_softmax_finds_the_peak_of_each_map():
    maps = torch.zeros(2, 3, 8, 16)
    maps[0, 0, 0, 0] = maps[0, 1, 7, 15] = maps[1, 2, 4, 8] = 50.0
    keypoints = SpatialSoftmax(8, 16)(maps)
    assert keypoints.shape == (2, 6)
    np.testing.assert_allclose(keypoints[0, :4].detach(), [-1, -1, 1, 1], atol=1e-3)
    np.testing.assert_allclose(
        keypoints[1, 4:].detach(), [8 / 15 * 2 - 1, 4 / 7 * 2 - 1], atol=1e-3
    )
    # A flat map has its expectation at the centre.
    np.testing.assert_allclose(keypoints[1, :2].detach(), [0, 0], atol=1e-6)


def test_the_network_predicts_a_chunk_per_observation():
    model = StudentPolicy(CONFIG)
    images = torch.randint(0, 255, (5, 2, 3, 32, 32), dtype=torch.uint8)
    out = model(images, torch.zeros(5, 15), torch.zeros(5, 256), torch.tensor([0, 1, 2, 3, 9]))
    assert out.twist.shape == (5, 4, 6)
    assert out.closed_logit.shape == out.opening.shape == (5, 4)
    with pytest.raises(ValueError, match="multiple of 8"):
        PolicyConfig(image_size=36)


def test_chunks_stop_at_the_episode_end_and_the_gripper_splits_closed_from_open():
    frames, states, actions, instructions, subtasks = synthetic(2)
    data = tensors(frames, states, actions, instructions, subtasks, CONFIG)
    assert data.episodes == 2 and len(data) == 2 * LENGTH
    batch = data.batch(torch.tensor([0, LENGTH - 2, LENGTH]), chunk=4)
    np.testing.assert_array_equal(batch.valid, [[1, 1, 1, 1], [1, 1, 0, 0], [1, 1, 1, 1]])
    np.testing.assert_array_equal(batch.subtask, [0, 1, 0])
    # Past the end the last frame repeats (masked out of the loss).
    np.testing.assert_array_equal(batch.twist[1, 2], batch.twist[1, 1])
    norm = data.normalization
    closed = actions[:, 6] < 0.01
    np.testing.assert_array_equal(data.closed.numpy(), closed)
    assert norm.closed_value == 0.0
    restored = Normalization.from_dict(norm.to_dict())
    assert restored.closed_below == norm.closed_below
    np.testing.assert_allclose(restored.action_mean, norm.action_mean, rtol=1e-6)


def test_idle_frames_are_the_waits_not_the_grasps():
    action = np.zeros((8, 7), np.float32)
    action[:, 6] = [0.08, 0.08, 0.08, 0.0, 0.0, 0.0, 0.0, 0.0]
    action[6, 0] = 0.05
    width = np.array([0.08, 0.08, 0.08, 0.08, 0.05, 0.03, 0.03, 0.03])
    # Waiting open (0-2), the close command (3), fingers closing (3-4), holding still (5),
    # moving (6), holding still again (7).
    np.testing.assert_array_equal(
        idle_frames(action, width), [True, True, True, False, False, True, False, True]
    )


def test_temporal_ensembling_blends_every_prediction_made_for_this_tick():
    ensemble = TemporalEnsemble(chunk=3, decay=0.5)
    first = np.array([[1.0], [2.0], [3.0]])
    second = np.array([[10.0], [20.0], [30.0]])
    third = np.array([[100.0], [200.0], [300.0]])
    assert ensemble.push(first)[0] == 1.0
    w = np.exp(-0.5 * np.arange(3))
    # Tick 1: the first chunk's step 1 (oldest, weight 1) and the second chunk's step 0.
    assert ensemble.push(second)[0] == pytest.approx((2.0 * w[0] + 10.0 * w[1]) / w[:2].sum())
    expected = (3.0 * w[0] + 20.0 * w[1] + 100.0 * w[2]) / w.sum()
    assert ensemble.push(third)[0] == pytest.approx(expected)
    # Only K chunks are kept: the first one has no prediction for tick 3.
    fourth = np.zeros((3, 1))
    assert ensemble.push(fourth)[0] == pytest.approx((30.0 * w[0] + 200.0 * w[1]) / w.sum())
    ensemble.reset()
    assert len(ensemble) == 0 and ensemble.push(third)[0] == 100.0
    with pytest.raises(ValueError, match="chunk of 3 actions"):
        ensemble.push(np.zeros((2, 1)))


def test_random_shift_moves_each_image_on_its_own():
    images = torch.zeros(64, 2, 3, 16, 16, dtype=torch.uint8)
    images[..., 8, 8] = 255
    shifted = random_shift(images, 3, torch.Generator().manual_seed(0))
    assert shifted.shape == images.shape and shifted.dtype == torch.uint8
    peaks = shifted.flatten(0, 1)[:, 0].flatten(1).argmax(1)
    rows, cols = peaks // 16, peaks % 16
    assert rows.min() >= 5 and rows.max() <= 11 and cols.min() >= 5 and cols.max() <= 11
    assert len(set(zip(rows.tolist(), cols.tolist(), strict=True))) > 10
    # Channels move together.
    np.testing.assert_array_equal(shifted[:, :, 0], shifted[:, :, 2])
    assert random_shift(images, 0, torch.Generator()) is images


def test_a_few_training_steps_lower_the_loss():
    data = tensors(*synthetic(16), CONFIG)
    result = train_policy(data, CONFIG, TrainConfig(steps=100, batch_size=24, shift=2))
    first = np.mean(result.losses[:10])
    last = np.mean(result.losses[-10:])
    assert last < 0.5 * first, (first, last)
    summary = result.summary()
    assert summary["steps"] == 100 and summary["seconds"] > 0 and summary["steps_per_s"] > 0
    batch = data.batch(torch.arange(len(data)), CONFIG.chunk)
    with torch.no_grad():
        out = result.model(batch.images, batch.state, batch.text, batch.subtask)
        assert float(chunk_loss(out, batch)) < first
    # The gripper's closed/open follows the task.
    closed = (out.closed_logit[:, 0] > 0).numpy()
    assert (closed == batch.closed[:, 0].numpy().astype(bool)).mean() > 0.9


def test_training_stops_at_its_time_limit():
    data = tensors(*synthetic(2), CONFIG)
    result = train_policy(data, CONFIG, TrainConfig(steps=100_000, batch_size=8, max_seconds=1.0))
    assert 0 < len(result.losses) < 100_000 and result.seconds < 10


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    frames, states, actions, instructions, subtasks = synthetic(4, seed=1)
    data = tensors(frames, states, actions, instructions, subtasks, CONFIG)
    result = train_policy(data, CONFIG, TrainConfig(steps=20, batch_size=16))
    path = save_checkpoint(tmp_path / "p.pt", result.model, data.normalization, {"steps": 20})
    before = PolicyRunner.load(path)
    after = PolicyRunner(load_checkpoint(path))
    assert after.checkpoint.training == {"steps": 20} and after.cameras == CAMERAS
    replay = []
    for i in range(5):
        a = before.act(frames[i], states[i], instructions[i], subtasks[i])
        b = after.act(frames[i], states[i], instructions[i], subtasks[i])
        assert a.shape == (7,) and a.dtype == np.float32
        assert a[6] == pytest.approx(data.normalization.closed_value) or a[6] > 0.01
        np.testing.assert_array_equal(a, b)
        replay.append(a)
    assert len(before.ensemble) == CONFIG.chunk
    before.reset()
    np.testing.assert_array_equal(before.act(frames[0], states[0], instructions[0]), replay[0])
    chunk = before.predict_chunk(frames[0], states[0], instructions[0])
    assert chunk.shape == (CONFIG.chunk, 8) and 0 <= chunk[:, 7].min() <= chunk[:, 7].max() <= 1
    with pytest.raises(PolicyInputError, match="missing \\['wrist'\\]"):
        before.act({"top": frames[0]["top"]}, states[0], instructions[0])
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad\.pt"):
        load_checkpoint(tmp_path / "bad.pt")


def test_train_command_learns_from_a_lerobot_dataset(tmp_path, capsys):
    frames, states, actions, instructions, subtasks = synthetic(6, seed=2)
    root = tmp_path / "ds"
    spec = DatasetSpec(cameras=CAMERAS, width=64, height=48)
    with DatasetWriter(root, spec) as writer:
        for start in range(0, len(actions), LENGTH):
            episode = writer.begin_episode(instructions[start])
            for i in range(start, start + LENGTH):
                if i > start and subtasks[i] != subtasks[i - 1]:
                    episode.begin_subtask(int(subtasks[i]), "second half")
                episode.add_frame(frames[i], states[i], actions[i])
            episode.finish(True)
    parser = argparse.ArgumentParser()
    register_train(parser)
    out = tmp_path / "ckpt" / "student.pt"
    args = parser.parse_args(
        [
            *("--dataset", str(root), "--out", str(out), "--steps", "60", "--batch", "16"),
            *("--image-size", "32", "--chunk", "4", "--keypoints", "8"),
        ]
    )
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert f"6 episodes, {6 * LENGTH} frames" in printed and "trained 60 steps" in printed
    idle = sum(
        idle_frames(actions[i : i + LENGTH], states[i : i + LENGTH, 7]).sum()
        for i in range(0, len(actions), LENGTH)
    )
    plot = cv2.imread(str(out.with_suffix(".loss.png")))
    assert plot is not None and plot.shape == (480, 800, 3)
    checkpoint = load_checkpoint(out)
    assert checkpoint.config.chunk == 4 and checkpoint.config.image_features == 8
    assert checkpoint.training["recorded_frames"] == 6 * LENGTH
    assert checkpoint.training["frames"] == 6 * LENGTH - idle
    assert checkpoint.training["final_loss"] < checkpoint.training["first_loss"]
    np.testing.assert_allclose(
        checkpoint.normalization.action_mean[:6], actions[:, :6].mean(axis=0), rtol=1e-4, atol=1e-6
    )
    opened = actions[actions[:, 6] >= 0.01, 6]
    assert checkpoint.normalization.action_mean[6] == pytest.approx(opened.mean())
    # Both subtasks of every episode took LENGTH / 2 frames at the dataset's 5 fps.
    half = LENGTH / 2 / spec.fps
    demonstrated = {i: (half, half) for i in set(instructions)}
    assert checkpoint.demonstrated.longest_s == demonstrated
    set_demonstrated(out, DemonstratedDurations())
    durations_only = parser.parse_args(
        ["--dataset", str(root), "--out", str(out), "--only-durations"]
    )
    assert durations_only.func(durations_only) == 0
    again = load_checkpoint(out)
    assert again.demonstrated.longest_s == demonstrated
    assert again.training == checkpoint.training
