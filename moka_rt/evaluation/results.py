"""Evaluation results: one record per episode, the paper-style success table, the failure
breakdown, and a bar chart."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

import cv2
import msgspec
import numpy as np

from moka_rt.episode.record import EpisodeRecord

ROMAN = ("I", "II", "III", "IV")


class SubtaskResult(msgspec.Struct, kw_only=True):
    index: int
    instruction: str
    outcome: str
    """``success``, ``reasoning_failure``, ``execution_failure`` or ``not_run``."""
    attempts: int
    reasons: list[str] = []
    runtime_s: list[float] = []
    """The runtime's own work per attempt (everything but the VLM's wait and the motion)."""
    vlm_s: list[float] = []
    execute_s: list[float] = []


class EpisodeResult(msgspec.Struct, kw_only=True):
    task: str
    seed: int
    success: bool
    subtasks: list[SubtaskResult]
    vlm_backend: str = ""
    duration_s: float = 0.0
    folder: str = ""
    error: str = ""


def parse_seeds(text: str) -> list[int]:
    """``"100-199"``, ``"3"`` or ``"1,5,9"`` (ranges inclusive) -> the seeds."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                first, last = (int(v) for v in part.split("-", 1))
                if last < first:
                    raise ValueError
                seeds.extend(range(first, last + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"--seeds {text!r}: expected A-B, N or a comma list like 1,5,9") from None
    if not seeds:
        raise ValueError(f"--seeds {text!r}: no seeds")
    return seeds


def from_record(record: EpisodeRecord, folder: str, expected_subtasks: int) -> EpisodeResult:
    """The evaluation view of an episode; subtasks the episode never reached count as
    ``not_run`` (the failure that stopped it is on an earlier subtask)."""
    subtasks = []
    count = max(expected_subtasks, len(record.plan), len(record.subtasks))
    for index in range(count):
        if index < len(record.subtasks):
            sub = record.subtasks[index]
            subtasks.append(
                SubtaskResult(
                    index=index,
                    instruction=sub.instruction,
                    outcome=sub.outcome or "not_run",
                    attempts=len(sub.attempts),
                    reasons=[a.reason for a in sub.attempts if a.reason],
                    runtime_s=[a.timings.get("runtime_s", 0.0) for a in sub.attempts],
                    vlm_s=[a.timings.get("vlm_s", 0.0) for a in sub.attempts],
                    execute_s=[a.timings.get("execute_s", 0.0) for a in sub.attempts],
                )
            )
        else:
            outcome = "reasoning_failure" if (record.plan_error and index == 0) else "not_run"
            subtasks.append(
                SubtaskResult(
                    index=index,
                    instruction="",
                    outcome=outcome,
                    attempts=0,
                    reasons=[record.plan_error] if record.plan_error else [],
                )
            )
    return EpisodeResult(
        task=record.task,
        seed=record.seed,
        success=record.success,
        subtasks=subtasks,
        vlm_backend=record.vlm_backend,
        duration_s=record.duration_s,
        folder=folder,
    )


def success_table(results: Sequence[EpisodeResult], label: str) -> str:
    """Per task and subtask, the success rate, in the layout of the paper's Table I."""
    tasks = sorted({r.task for r in results}, key=lambda t: [r.task for r in results].index(t))
    header = ["method"]
    cells = [label]
    for task in tasks:
        mine = [r for r in results if r.task == task]
        n_sub = max(len(r.subtasks) for r in mine)
        for i in range(n_sub):
            header.append(f"{task} {ROMAN[i]}")
            ok = sum(1 for r in mine if i < len(r.subtasks) and r.subtasks[i].outcome == "success")
            cells.append(f"{ok / len(mine):.2f}")
        header.append(f"{task} task")
        cells.append(f"{sum(r.success for r in mine) / len(mine):.2f}")
    return _table([header, cells], transpose=True)


def failure_table(results: Sequence[EpisodeResult]) -> str:
    rows = [
        [
            "task",
            "subtask",
            "episodes",
            "success",
            "reasoning failure",
            "execution failure",
            "not run",
            "attempts (mean)",
        ]
    ]
    for task in dict.fromkeys(r.task for r in results):
        mine = [r for r in results if r.task == task]
        for i in range(max(len(r.subtasks) for r in mine)):
            subs = [r.subtasks[i] for r in mine if i < len(r.subtasks)]
            count = {
                o: sum(s.outcome == o for s in subs)
                for o in ("success", "reasoning_failure", "execution_failure", "not_run")
            }
            attempts = [s.attempts for s in subs if s.attempts]
            rows.append(
                [
                    task,
                    ROMAN[i],
                    str(len(subs)),
                    str(count["success"]),
                    str(count["reasoning_failure"]),
                    str(count["execution_failure"]),
                    str(count["not_run"]),
                    f"{statistics.mean(attempts):.2f}" if attempts else "-",
                ]
            )
    return _table(rows)


def runtime_summary(results: Sequence[EpisodeResult]) -> dict[str, float]:
    own = [t for r in results for s in r.subtasks for t in s.runtime_s]
    vlm = [t for r in results for s in r.subtasks for t in s.vlm_s]
    return {
        "runtime_per_attempt_median_ms": 1e3 * statistics.median(own) if own else float("nan"),
        "runtime_per_attempt_p90_ms": 1e3 * float(np.percentile(own, 90)) if own else float("nan"),
        "vlm_per_attempt_median_ms": 1e3 * statistics.median(vlm) if vlm else float("nan"),
        "episodes": float(len(results)),
        "episode_success_rate": (
            sum(r.success for r in results) / len(results) if results else float("nan")
        ),
    }


def _table(rows: list[list[str]], transpose: bool = False) -> str:
    if transpose:
        rows = [list(col) for col in zip(*rows, strict=True)]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [
        "| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"
        for row in rows
    ]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def failure_chart(
    results: Sequence[EpisodeResult], width: int = 1000, height: int = 420
) -> np.ndarray:
    """A stacked bar chart (RGB): per task and subtask, success / reasoning / execution."""
    colours = {
        "success": (46, 160, 67),
        "reasoning_failure": (230, 150, 20),
        "execution_failure": (200, 50, 50),
        "not_run": (180, 180, 180),
    }
    bars = []
    for task in dict.fromkeys(r.task for r in results):
        mine = [r for r in results if r.task == task]
        for i in range(max(len(r.subtasks) for r in mine)):
            subs = [r.subtasks[i] for r in mine if i < len(r.subtasks)]
            bars.append(
                (
                    f"{task[:12]} {ROMAN[i]}",
                    {o: sum(s.outcome == o for s in subs) / max(1, len(subs)) for o in colours},
                )
            )
    image = np.full((height, width, 3), 255, np.uint8)
    left, bottom, top = 60, height - 125, 40
    span = (width - left - 20) / max(1, len(bars))
    for k in range(0, 11, 2):
        y = int(bottom - (bottom - top) * k / 10)
        cv2.line(image, (left, y), (width - 20, y), (230, 230, 230), 1)
        cv2.putText(
            image,
            f"{k / 10:.1f}",
            (10, y + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (80, 80, 80),
            1,
            cv2.LINE_AA,
        )
    for j, (name, shares) in enumerate(bars):
        x0 = int(left + j * span + span * 0.15)
        x1 = int(left + (j + 1) * span - span * 0.15)
        y = bottom
        for outcome, share in shares.items():
            h = int((bottom - top) * share)
            cv2.rectangle(image, (x0, y - h), (x1, y), colours[outcome], -1)
            y -= h
        text_img = np.full((18, 110, 3), 255, np.uint8)
        cv2.putText(
            text_img, name, (0, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (40, 40, 40), 1, cv2.LINE_AA
        )
        rotated = cv2.rotate(text_img, cv2.ROTATE_90_COUNTERCLOCKWISE)
        cx = (x0 + x1) // 2 - 9
        rotated = rotated[: height - bottom - 5, : max(0, width - cx)]
        h_, w_ = rotated.shape[:2]
        region = image[bottom + 5 : bottom + 5 + h_, cx : cx + w_]
        region[...] = np.minimum(region, rotated)
    x = left
    for outcome, colour in colours.items():
        cv2.rectangle(image, (x, 12), (x + 14, 26), colour, -1)
        cv2.putText(
            image,
            outcome.replace("_", " "),
            (x + 20, 24),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (40, 40, 40),
            1,
            cv2.LINE_AA,
        )
        x += 190
    return image
