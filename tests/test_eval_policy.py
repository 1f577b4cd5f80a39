"""``moka-rt eval --policy``: a freshly trained tiny student runs one drawer_closing episode in
a lockstep worker (the policy actor in place of reasoning, grasping and the controller) and
the episode is reported in the evaluation tables and results."""

from __future__ import annotations

import subprocess

import msgspec
import numpy as np
import torch

from moka_rt.evaluation.results import EpisodeResult
from moka_rt.policy.checkpoint import save_checkpoint
from moka_rt.policy.data import DemonstrationSet
from moka_rt.policy.model import PolicyConfig
from moka_rt.policy.text import encode_instruction
from moka_rt.policy.train import TrainConfig, train_policy
from tests.kernel_harness import REPO, moka_rt


def tiny_student(path) -> None:
    torch.set_num_threads(1)
    config = PolicyConfig(image_size=32, image_features=8, hidden=32)
    rng = np.random.default_rng(0)
    n = 32
    images = rng.integers(0, 255, (n, 3, 3, 32, 32), dtype=np.uint8)
    states = rng.normal(0, 1, (n, 15)).astype(np.float32)
    actions = rng.normal(0, 0.02, (n, 7)).astype(np.float32)
    text = np.tile(encode_instruction("Close the drawer.", config.text_dim), (n, 1))
    data = DemonstrationSet.from_arrays(images, states, text, actions)
    result = train_policy(data, config, TrainConfig(steps=5, batch_size=8))
    save_checkpoint(path, result.model, data.normalization)


def test_eval_policy_runs_and_reports_one_episode(tmp_path):
    checkpoint = tmp_path / "student.pt"
    tiny_student(checkpoint)
    results = tmp_path / "results.json"
    run = subprocess.run(
        moka_rt(
            "eval",
            "--policy",
            str(checkpoint),
            "--tasks",
            "drawer_closing",
            "--seeds",
            "100",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "eval"),
            "--json",
            str(results),
            "--set",
            "orchestrator.policy_time_limit_s=4",
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "MOKA distilled (student.pt) [policy]" in run.stdout
    assert "1 episodes in" in run.stdout
    (result,) = msgspec.json.decode(results.read_bytes(), type=list[EpisodeResult])
    assert (result.task, result.seed, result.vlm_backend, result.error) == (
        "drawer_closing",
        100,
        "policy",
        "",
    )
    (subtask,) = result.subtasks
    assert subtask.outcome in ("success", "execution_failure") and subtask.attempts == 1
    if subtask.outcome == "execution_failure":
        assert "still false after 4 s" in " ".join(subtask.reasons)
