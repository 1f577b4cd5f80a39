"""What an episode leaves behind: ``episode.json`` (these Structs) and its pictures, written
atomically (a temporary file, then a rename) so an interrupted run never leaves half a file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import msgspec

from moka_rt import msgs

OUTCOMES = ("success", "reasoning_failure", "execution_failure")


class AttemptRecord(msgspec.Struct, kw_only=True, omit_defaults=False):
    """One try at a subtask: fresh perception, a reply, its execution and check."""

    attempt: int
    outcome: str = ""
    """``success``, ``reasoning_failure`` or ``execution_failure``."""
    reason: str = ""
    reply_text: str = ""
    reply: msgs.MotionReply | None = None
    reasoning_attempts: int = 0
    judged_problems: list[str] = []
    """In simulation: how the reply misses the ground-truth parts (empty = it matches)."""
    points: dict[str, list[float]] = {}
    """The lifted keypoints and waypoints (world metres)."""
    grasp: msgs.GraspCandidate | None = None
    motion_status: str = ""
    motion_reason: str = ""
    checked: bool | None = None
    check_reason: str = ""
    """The VLM's reason, when a VLM did the success check."""
    marks_image: str = ""
    affordance_image: str = ""
    timings: dict[str, float] = {}
    """Seconds per stage; ``vlm_s`` is the VLM's wait, ``runtime_s`` everything else but the
    motion itself."""


class SubtaskRecord(msgspec.Struct, kw_only=True, omit_defaults=False):
    index: int
    instruction: str
    object_grasped: str
    object_unattached: str
    motion_direction: str
    outcome: str = ""
    attempts: list[AttemptRecord] = []


class EpisodeRecord(msgspec.Struct, kw_only=True, omit_defaults=False):
    task: str
    seed: int
    instruction: str
    vlm_backend: str = ""
    """The VLM backend used: ``oracle`` when the simulator's ground truth answered."""
    vlm_model: str = ""
    clock: str = ""
    plan: list[msgs.PlannedSubtask] = []
    plan_text: str = ""
    plan_error: str = ""
    plan_image: str = ""
    subtasks: list[SubtaskRecord] = []
    success: bool = False
    outcome: str = ""
    started_unix: float = 0.0
    duration_s: float = 0.0
    video: str = ""
    config: dict[str, object] = {}


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_episode(folder: Path, record: EpisodeRecord) -> Path:
    path = folder / "episode.json"
    write_atomic(path, msgspec.json.format(msgspec.json.encode(record), indent=2))
    return path


def load_episode(path: Path) -> EpisodeRecord:
    return msgspec.json.decode(Path(path).read_bytes(), type=EpisodeRecord)
