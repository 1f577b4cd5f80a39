"""The MOKA episode end to end, across processes, in lockstep: ``moka-rt run`` of the shipped
task configs with the oracle; an injected wrong keypoint is recorded as a reasoning failure and
the retry succeeds; a reply that never validates ends the subtask and the episode cleanly, the
robot at rest."""

from __future__ import annotations

import asyncio
import http.server
import json
import subprocess
import threading
from pathlib import Path

import numpy as np

from moka_rt import msgs
from moka_rt.episode.record import load_episode
from tests.kernel_harness import REPO, client_context, free_port, moka_rt, spawn

PANDA_NEUTRAL = [0.0, -1.45, 0.0, -2.75, 0.0, 2.9, 0.7853981633974483]


def episode_args(tmp_path: Path, task: str, port: int, *sets: str) -> list[str]:
    overrides = [
        f"runtime.namespace=ep{port}",
        f'runtime.listen=["tcp/127.0.0.1:{port}"]',
        'runtime.clock="lockstep"',
        f'orchestrator.output_dir="{tmp_path / "runs"}"',
        "orchestrator.video_hz=1",
        *sets,
    ]
    args = ["run", str(REPO / "configs" / "sim" / f"{task}.toml")]
    for s in overrides:
        args += ["--set", s]
    return moka_rt(*args)


def only_episode(tmp_path: Path):
    (folder,) = (tmp_path / "runs").iterdir()
    return folder, load_episode(folder / "episode.json")


def test_drawer_closing_episode_succeeds_with_the_oracle(tmp_path):
    port = free_port()
    run = subprocess.run(
        episode_args(tmp_path, "drawer_closing", port),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "SUCCESS" in run.stdout and "motion query" in run.stdout
    folder, record = only_episode(tmp_path)
    assert record.success and record.vlm_backend == "oracle"
    (sub,) = record.subtasks
    assert sub.outcome == "success" and sub.attempts[0].reply.target_keypoint.startswith("Q")
    for name in (
        "episode.json",
        "report.html",
        "plan_input.png",
        sub.attempts[0].marks_image,
        sub.attempts[0].affordance_image,
        "top.mp4",
    ):
        assert (folder / name).stat().st_size > 0, name
    report = (folder / "report.html").read_text()
    assert "oracle" in report and "data:image/png;base64" in report


def test_wrong_keypoint_is_a_reasoning_failure_and_the_retry_succeeds(tmp_path):
    port = free_port()
    run = subprocess.run(
        episode_args(
            tmp_path,
            "drawer_closing",
            port,
            "reasoning.vlm.oracle_wrong_keypoint_rate=1.0",
            "reasoning.vlm.oracle_inject_first=1",
            "orchestrator.execute_misjudged=false",
            "orchestrator.video_hz=0",
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    _, record = only_episode(tmp_path)
    first, second = record.subtasks[0].attempts[:2]
    assert first.outcome == "reasoning_failure"
    assert any("target keypoint" in p for p in first.judged_problems)
    assert first.motion_status == ""  # not executed
    assert second.outcome == "success" and not second.judged_problems
    assert record.success


class _GarbageVLM(http.server.BaseHTTPRequestHandler):
    """An OpenAI-compatible endpoint: a valid plan, then motion replies that never validate."""

    def do_POST(self) -> None:
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        text = json.dumps(body)
        if "grasp_keypoint" in text:
            reply = 'I think the robot should push it. {"target_keypoint": "Q99"}'
        else:
            reply = json.dumps(
                [
                    {
                        "instruction": "Close the drawer",
                        "object_grasped": "",
                        "object_unattached": "drawer",
                        "motion_direction": "push forward",
                    }
                ]
            )
        out = json.dumps(
            {
                "choices": [{"message": {"role": "assistant", "content": reply}}],
                "model": "garbage-1",
                "usage": {"prompt_tokens": 1, "completion_tokens": 1},
            }
        ).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)

    def log_message(self, *_args: object) -> None:
        pass


async def test_a_reply_that_never_validates_ends_cleanly_with_the_robot_at_rest(tmp_path):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _GarbageVLM)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = free_port()
    try:
        argv = episode_args(
            tmp_path,
            "drawer_closing",
            port,
            'reasoning.vlm.backend="openai"',
            'reasoning.vlm.model="garbage-1"',
            f'reasoning.vlm.base_url="http://127.0.0.1:{server.server_port}/v1"',
            'reasoning.vlm.api_key_env=""',
            "reasoning.reasks=1",
            "orchestrator.attempts=2",
            "orchestrator.video_hz=0",
        )
        states: list[msgs.RobotState] = []
        with spawn(argv) as proc:
            async with client_context(port, f"ep{port}") as ctx:
                sub = ctx.subscribe("robot/state", msgs.RobotState)
                while proc.poll() is None:
                    latest = sub.latest()
                    if latest is not None:
                        states.append(latest)
                    await asyncio.sleep(0.05)
            output = proc.stdout.read()
        assert proc.returncode == 1, output[-3000:]
    finally:
        server.shutdown()
    _, record = only_episode(tmp_path)
    assert record.vlm_backend == "openai" and record.vlm_model == "garbage-1"
    (sub,) = record.subtasks
    assert sub.outcome == "reasoning_failure" and len(sub.attempts) == 2
    assert all(a.outcome == "reasoning_failure" and a.reasoning_attempts == 2 for a in sub.attempts)
    assert "Q99" in sub.attempts[0].reason
    final = states[-1]
    assert max(abs(v) for v in final.joint_velocities) < 0.05
    assert np.abs(np.array(final.joint_positions) - PANDA_NEUTRAL).max() < 0.05


def test_replay_reproduces_a_recorded_episode(tmp_path):
    record = tmp_path / "transcript.jsonl"
    first = tmp_path / "first"
    first.mkdir()
    run = subprocess.run(
        episode_args(
            first,
            "drawer_closing",
            free_port(),
            f'reasoning.vlm.record="{record}"',
            "orchestrator.video_hz=0",
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-2000:]
    second = tmp_path / "second"
    second.mkdir()
    run = subprocess.run(
        episode_args(
            second,
            "drawer_closing",
            free_port(),
            'reasoning.vlm.backend="replay"',
            f'reasoning.vlm.replay="{record}"',
            "orchestrator.video_hz=0",
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-2000:]
    _, recorded = only_episode(first)
    _, replayed = only_episode(second)
    assert replayed.vlm_backend == "replay of oracle"
    assert replayed.plan_text == recorded.plan_text
    texts = [a.reply_text for s in recorded.subtasks for a in s.attempts]
    assert [a.reply_text for s in replayed.subtasks for a in s.attempts] == texts
    assert "api_key" not in record.read_text().lower()


def test_no_hierarchy_asks_one_query_on_every_object_and_a_retry_asks_it_again(tmp_path):
    """The paper's ablation: plan and motion in one query on every object's marks; a reply
    judged wrong is a reasoning failure, and the retry marks the scene and asks again."""
    run = subprocess.run(
        episode_args(
            tmp_path,
            "drawer_closing",
            free_port(),
            "orchestrator.hierarchy=false",
            "reasoning.vlm.oracle_wrong_keypoint_rate=1.0",
            "reasoning.vlm.oracle_inject_first=1",
            "orchestrator.execute_misjudged=false",
            "orchestrator.video_hz=0",
        ),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "single query" in run.stdout and "motion query" not in run.stdout
    folder, record = only_episode(tmp_path)
    assert record.success and record.plan_image == "single_query_marks.png"
    assert (folder / "single_query_marks.png").stat().st_size > 0
    (sub,) = record.subtasks
    first, second = sub.attempts[:2]
    assert first.outcome == "reasoning_failure" and first.motion_status == ""
    assert any("target keypoint" in p for p in first.judged_problems)
    assert second.outcome == "success" and second.reply_text != first.reply_text
    # Every object of the scene was marked, one letter each, the task's part first: the
    # drawer's marks are P (with the hierarchy, an unattached object's are Q).
    assert second.reply.target_keypoint.startswith("P")
    # Each query was timed in the attempt that asked it: the marks and the VLM wait.
    assert all("vlm_s" in a.timings and a.timings["marks_s"] > 0 for a in (first, second))


def _motion_requests(transcript: Path) -> list[dict]:
    lines = [json.loads(line) for line in transcript.read_text().splitlines()]
    return [line["request"] for line in lines if line["request"]["purpose"] == "motion"]


def test_in_context_mode_shows_successes_of_other_seeds_before_the_query(tmp_path):
    """A success saves its (annotated image, subtask, reply); an in-context episode on another
    seed puts it before its own query as a user turn and the assistant's reply, and an episode
    on the saved seed itself never sees it."""
    examples = tmp_path / "examples"

    def episode(name: str, seed: int, *sets: str) -> Path:
        out = tmp_path / name
        out.mkdir()
        transcript = out / "transcript.jsonl"
        run = subprocess.run(
            episode_args(
                out,
                "drawer_closing",
                free_port(),
                f"sim.seed={seed}",
                f'reasoning.vlm.record="{transcript}"',
                "orchestrator.video_hz=0",
                *sets,
            ),
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        return transcript

    episode("source", 3, f'orchestrator.examples_dir="{examples}"')
    saved = list(examples.glob("*/*"))
    assert len(saved) == 1
    in_context = ('reasoning.mode="in-context"', f'reasoning.examples_dir="{examples}"')
    (other,) = _motion_requests(episode("other", 4, *in_context))
    roles = [m["role"] for m in other["messages"]]
    assert roles == ["system", "user", "assistant", "user"], roles
    example_reply = other["messages"][2]["parts"][0]["text"]
    (source,) = _motion_requests(tmp_path / "source" / "transcript.jsonl")
    assert len(source["messages"]) == 2
    assert example_reply.strip() and "target_keypoint" in example_reply
    (own,) = _motion_requests(episode("own", 3, *in_context))
    assert [m["role"] for m in own["messages"]] == ["system", "user"], "its own seed is excluded"
