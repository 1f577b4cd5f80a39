"""Demonstration datasets: written, read back aligned through lossy video, failures skipped,
metadata consistent, interrupted writes repaired, and the recorded twist."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from moka_rt.dataset import (
    DatasetError,
    DatasetFormatError,
    DatasetReader,
    DatasetSpec,
    DatasetWriter,
    twist_toward,
)
from moka_rt.dataset.actions import quat_multiply

W, H = 64, 48
BITS = 6
SPEC = DatasetSpec(fps=5, cameras=("top", "wrist"), width=W, height=H)


def pattern(frame: int, camera: int) -> np.ndarray:
    """A frame whose index is written as 6 black/white bars, the camera as the bottom band."""
    image = np.zeros((H, W, 3), np.uint8)
    bar = W // BITS
    for bit in range(BITS):
        if frame >> bit & 1:
            image[: H // 2, bit * bar : (bit + 1) * bar] = 255
    image[H // 2 :, :, camera] = 255
    return image


def read_pattern(image: np.ndarray) -> tuple[int, int]:
    bar = W // BITS
    top = image[: H // 2].astype(float).mean(axis=(0, 2))
    frame = sum(1 << b for b in range(BITS) if top[b * bar + 2 : (b + 1) * bar - 2].mean() > 128)
    camera = int(np.argmax(image[3 * H // 4].astype(float).mean(axis=0)))
    return frame, camera


def record(writer: DatasetWriter, instruction: str, frames: int, success: bool, seed: int = 0):
    episode = writer.begin_episode(instruction, task_name="drawer_closing", seed=seed)
    episode.begin_subtask(0, "first")
    for i in range(frames):
        if i == frames // 2:
            episode.begin_subtask(1, "second")
        state = np.full(15, seed * 1000 + i, np.float32)
        action = np.arange(7, dtype=np.float32) + i
        episode.add_frame({"top": pattern(i, 0), "wrist": pattern(i, 1)}, state, action)
    return episode.finish(success)


def test_frames_and_actions_read_back_aligned(tmp_path):
    with DatasetWriter(tmp_path / "ds", SPEC) as writer:
        assert record(writer, "close the drawer", 40, True, seed=7).index == 0
    reader = DatasetReader(tmp_path / "ds")
    episode = reader.episode(0)
    assert episode.meta.seed == 7 and episode.meta.task_name == "drawer_closing"
    assert episode.meta.subtasks == ("first", "second") and episode.meta.subtask_starts == (0, 20)
    np.testing.assert_allclose(episode.timestamp, np.arange(40) / 5, atol=1e-6)
    for camera_index, camera in enumerate(("top", "wrist")):
        frames = episode.images[camera]
        assert frames.shape == (40, H, W, 3) and frames.dtype == np.uint8
        for i, frame in enumerate(frames):
            assert read_pattern(frame) == (i, camera_index), f"{camera} frame {i}"
    for i in range(40):
        assert episode.state[i, 0] == 7000 + i
        np.testing.assert_array_equal(episode.action[i], np.arange(7) + i)
    np.testing.assert_array_equal(episode.subtask_index, [0] * 20 + [1] * 20)


def test_failed_episodes_are_skipped_unless_kept(tmp_path):
    with DatasetWriter(tmp_path / "a", SPEC) as writer:
        assert record(writer, "x", 5, True).kept
        failed = record(writer, "y", 5, False)
        assert not failed.kept and failed.index == -1
        assert record(writer, "x", 6, True).index == 1
        empty = writer.begin_episode("z").finish(True)
        assert not empty.kept and "no frames" in empty.reason
    reader = DatasetReader(tmp_path / "a")
    assert [e.length for e in reader.episodes] == [5, 6] and reader.tasks == ["x"]
    assert not list((tmp_path / "a" / ".staging").iterdir())
    with DatasetWriter(tmp_path / "b", SPEC, keep_failed=True) as writer:
        record(writer, "y", 5, False)
    assert DatasetReader(tmp_path / "b").episodes[0].success is False


def test_metadata_is_consistent(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, SPEC) as writer:
        for seed, (task, n) in enumerate([("a", 4), ("b", 7), ("a", 3)]):
            record(writer, task, n, True, seed=seed)
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 5
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 14, 2)
    assert info["splits"] == {"train": "0:3"}
    assert info["features"]["observation.images.top"]["shape"] == [H, W, 3]
    assert info["features"]["action"]["names"] == ["vx", "vy", "vz", "wx", "wy", "wz", "gripper"]
    reader = DatasetReader(root)
    assert reader.tasks == ["a", "b"]
    starts = [e.row["dataset_from_index"] for e in reader.episodes]
    ends = [e.row["dataset_to_index"] for e in reader.episodes]
    assert starts == [0, 4, 11] and ends == [4, 11, 14]
    actions = []
    for e in reader.episodes:
        episode = reader.episode(e.index, images=False)
        assert episode.task_index == reader.tasks.index(e.instruction)
        assert episode.images == {}
        actions.append(episode.action)
    actions = np.concatenate(actions)
    stats = reader.stats["action"]
    assert stats.count == 14
    np.testing.assert_allclose(stats.mean, actions.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats.std, actions.std(axis=0), rtol=1e-6)
    assert reader.stats["observation.images.top"].mean.shape == (3, 1, 1)


def test_reopening_appends_and_rejects_other_features(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, SPEC) as writer:
        record(writer, "a", 3, True)
        with pytest.raises(DatasetError, match="another writer"):
            DatasetWriter(root)
    with DatasetWriter(root) as writer:
        assert writer.total_episodes == 1
        record(writer, "a", 4, True)
    assert len(DatasetReader(root)) == 2
    other = DatasetSpec(fps=10, cameras=("top", "wrist"), width=W, height=H)
    with pytest.raises(DatasetFormatError, match="fps: 5 on disk, 10 wanted"):
        DatasetWriter(root, other)


CRASH = """
import os, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_dataset_roundtrip import SPEC, pattern, record
from moka_rt.dataset import DatasetWriter, writer as writer_module
writer = DatasetWriter({root!r}, SPEC)
record(writer, "kept", 3, True)
if {mode!r} == "mid-episode":
    episode = writer.begin_episode("lost")
    episode.add_frame({{"top": pattern(0, 0), "wrist": pattern(0, 1)}}, np.zeros(15), np.zeros(7))
    os._exit(3)
real_replace = os.replace
def dying_replace(src, dst):
    if "meta/episodes" in str(dst):
        os._exit(3)
    real_replace(src, dst)
writer_module.os.replace = dying_replace
record(writer, "lost", 4, True)
"""


@pytest.mark.parametrize("mode", ["mid-episode", "mid-commit"])
def test_an_interrupted_write_leaves_no_half_episode(tmp_path, mode):
    root = tmp_path / "ds"
    script = CRASH.format(
        tests=str(__import__("pathlib").Path(__file__).parent), root=str(root), mode=mode
    )
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], timeout=60)
    assert result.returncode == 3
    with DatasetWriter(root) as writer:
        assert writer.total_episodes == 1 and writer.tasks == ["kept"]
        record(writer, "next", 2, True)
    reader = DatasetReader(root)
    assert [e.instruction for e in reader.episodes] == ["kept", "next"]
    assert [e.length for e in reader.episodes] == [3, 2]
    assert reader.tasks == ["kept", "next"]
    assert read_pattern(reader.episode(1).images["wrist"][1]) == (1, 1)
    assert not list((root / ".staging").iterdir())


def test_twist_moves_the_fingertip_to_the_command_in_one_period():
    yaw = math.radians(20)
    current = np.array([0.0, 1.0, 0.0, 0.0])
    target = quat_multiply(np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]), current)
    linear, angular = twist_toward([0.4, 0, 0.3], current, [0.42, -0.01, 0.3], target, 0.2)
    np.testing.assert_allclose(linear, [0.1, -0.05, 0.0], atol=1e-9)
    np.testing.assert_allclose(angular, [0, 0, yaw / 0.2], atol=1e-9)
    fast, spin = twist_toward([0, 0, 0], current, [1.0, 0, 0], target, 0.2, max_angular=1.0)
    assert np.linalg.norm(fast) == pytest.approx(1.0) and np.linalg.norm(spin) == pytest.approx(1.0)
