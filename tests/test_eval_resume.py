"""An evaluation stopped half-way (SIGTERM, like Ctrl-C) stops its worker runtimes, keeps the
finished episodes in ``--json``, and ``--resume`` runs only the rest."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

from tests.kernel_harness import REPO, moka_rt

SEEDS = 4


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline:
            found.append(int(entry.name))
    return found


def _episodes(path: Path) -> list[dict]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return []


def test_an_interrupted_evaluation_keeps_its_episodes_and_resumes(tmp_path):
    results = tmp_path / "results.json"
    argv = moka_rt(
        "eval",
        *("--tasks", "drawer_closing", "--seeds", f"0-{SEEDS - 1}", "--workers", "1"),
        *("--out", str(tmp_path / "out"), "--json", str(results)),
        *("--set", "orchestrator.video_hz=0"),
    )
    proc = subprocess.Popen(
        argv,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 240
        while not _episodes(results) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert _episodes(results), "no episode finished"
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, output[-2000:]
    assert "stopped by SIGTERM" in output and "--resume" in output
    assert _processes_mentioning(str(tmp_path)) == [], "a worker runtime outlived the evaluation"
    kept = _episodes(results)
    assert 1 <= len(kept) < SEEDS

    run = subprocess.run([*argv, "--resume"], cwd=REPO, capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert f"resuming: {len(kept)} episodes done, {SEEDS - len(kept)} to go" in run.stdout
    final = _episodes(results)
    assert sorted(e["seed"] for e in final) == list(range(SEEDS))
    before = {e["seed"]: e for e in kept}
    assert all(before[s] == e for s, e in ((e["seed"], e) for e in final) if s in before)
