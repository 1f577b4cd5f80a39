"""``moka-rt collect`` end to end: two successful drawer_closing episodes from two lockstep
worker runtimes become one dataset whose frames, states and actions read back aligned."""

from __future__ import annotations

import subprocess
import time

import numpy as np

from moka_rt.dataset import DatasetReader
from tests.kernel_harness import REPO, moka_rt

PERIOD_S = 0.2


def agreement(moved: np.ndarray, commanded: np.ndarray, lag: int) -> float:
    """Cosine of the commanded velocities and the displacements ``lag`` ticks after them."""
    d = moved[max(lag, 0) : len(moved) + min(lag, 0)]
    v = commanded[max(-lag, 0) : len(commanded) - max(lag, 0)]
    return float(np.sum(d * v) / np.sqrt(np.sum(d * d) * np.sum(v * v)))


def test_collect_writes_two_aligned_drawer_closing_episodes(tmp_path):
    dataset = tmp_path / "demos"
    started = time.monotonic()
    run = subprocess.run(
        moka_rt(
            "collect",
            "--tasks",
            "drawer_closing",
            "--seeds",
            "0-1",
            "--workers",
            "2",
            "--out",
            str(dataset),
            "--work",
            str(tmp_path / "work"),
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "2 episodes kept of 2 run" in run.stdout and "kept 2/2" in run.stdout
    assert time.monotonic() - started < 120
    assert not (tmp_path / "work" / "shards").exists()

    reader = DatasetReader(dataset)
    assert len(reader) == 2 and reader.tasks == ["Close the drawer."]
    assert [(e.task_name, e.seed) for e in reader.episodes] == [
        ("drawer_closing", 0),
        ("drawer_closing", 1),
    ]
    for meta in reader.episodes:
        assert meta.success and meta.subtasks == ("Push the drawer closed.",)
        episode = reader.episode(meta.index)
        length = meta.length
        assert length > 20 and episode.action.shape == (length, 7)
        for camera in ("top", "front", "wrist"):
            frames = episode.images[camera]
            assert frames.shape[0] == length and frames.std() > 5
        # Frame i's action is the twist that moved the fingertip from frame i to frame i + 1:
        # the commanded velocity agrees with the displacement that followed it, better than
        # with the displacement one tick earlier or later (frames sampled at their own tick).
        moved = (episode.state[1:, :3] - episode.state[:-1, :3]) / PERIOD_S
        commanded = episode.action[:-1, :3]
        aligned = agreement(moved, commanded, 0)
        assert aligned > 0.9
        assert aligned > max(agreement(moved, commanded, -1), agreement(moved, commanded, 1))
        # The wrist camera sees the arm move: its frames change most where the arm moves.
        wrist = episode.images["wrist"].astype(np.float32)
        change = np.abs(np.diff(wrist, axis=0)).mean(axis=(1, 2, 3))
        speed = np.linalg.norm(moved, axis=1)
        assert np.corrcoef(change, speed)[0, 1] > 0.3
