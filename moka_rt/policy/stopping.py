"""When a student's subtask ends without success: at its time limit (derived from the
demonstrations when the checkpoint knows them) or once the arm has stood still.

The time limit: a subtask the demonstrations never took longer than ``D`` seconds of runtime
(MOKA's waits for perception and reasoning included) is failed after ``factor * D``, or after
the configured limit if that is shorter or nothing was demonstrated.

Standing still: a student that has not moved for longer than its action chunk sees the same
images and state at every tick, so it predicts the same standing action again (the temporal
ensemble then only blends chunks predicted from that pose): it does not start on its own.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StoppingRules:
    """How a checked subtask ends without success (see the module docstring)."""

    demonstration_factor: float = 1.5
    """Fail after this many times the subtask's longest demonstration (0: not used)."""
    still_s: float = 0.0
    """Fail once the arm has stood still this long (0: never)."""
    still_distance_m: float = 0.005
    still_angle_rad: float = 0.05
    still_gripper_m: float = 0.002

    def limit(
        self, period_s: float, time_limit_s: float, demonstrated_s: float | None
    ) -> SubtaskLimit:
        """The subtask's :class:`SubtaskLimit`."""
        return subtask_limit(period_s, time_limit_s, demonstrated_s, self.demonstration_factor)

    def stillness(self, period_s: float) -> StillnessWindow:
        return StillnessWindow(
            round(self.still_s / period_s),
            self.still_distance_m,
            self.still_angle_rad,
            self.still_gripper_m,
        )


@dataclass(frozen=True)
class SubtaskLimit:
    """A subtask's time limit in control ticks (0: none) and how it was set."""

    ticks: int
    seconds: float
    origin: str
    """Says where the limit comes from, e.g. ``1.5 x the longest demonstration (20.2 s)``."""


def subtask_limit(
    period_s: float, time_limit_s: float, demonstrated_s: float | None, factor: float
) -> SubtaskLimit:
    """The shorter of ``time_limit_s`` (0: none) and ``factor`` times the longest demonstration
    ``demonstrated_s`` (None or ``factor`` 0: not used), in whole ticks of ``period_s``."""
    if period_s <= 0:
        raise ValueError(f"the control period must be positive, got {period_s} s")
    candidates: list[tuple[float, str]] = []
    if time_limit_s > 0:
        candidates.append((time_limit_s, "the time limit"))
    if demonstrated_s is not None and demonstrated_s > 0 and factor > 0:
        origin = f"{factor:g} x the longest demonstration ({demonstrated_s:g} s)"
        candidates.append((factor * demonstrated_s, origin))
    if not candidates:
        return SubtaskLimit(0, 0.0, "no limit")
    seconds, origin = min(candidates)
    ticks = max(1, math.ceil(seconds / period_s - 1e-9))
    return SubtaskLimit(ticks, ticks * period_s, origin)


class StillnessWindow:
    """The arm's last ``ticks`` poses; :meth:`push` says whether they all lie within the
    tolerances of the newest one (fingertip position, orientation, gripper width)."""

    def __init__(
        self,
        ticks: int,
        distance_m: float = 0.005,
        angle_rad: float = 0.05,
        gripper_m: float = 0.002,
    ) -> None:
        if ticks < 0:
            raise ValueError(f"a stillness window needs ticks >= 0, got {ticks}")
        self.ticks = ticks
        self.distance_m = distance_m
        self.angle_rad = angle_rad
        self.gripper_m = gripper_m
        self._poses: deque[tuple[np.ndarray, np.ndarray, float]] = deque(maxlen=max(ticks, 1))

    def reset(self) -> None:
        self._poses.clear()

    def push(self, position, quaternion, gripper_width: float) -> bool:
        """Add this tick's pose; True when the window is full and the arm stood still in it
        (always False for a window of 0 ticks)."""
        if self.ticks == 0:
            return False
        pose = (np.asarray(position, dtype=float), np.asarray(quaternion, dtype=float))
        self._poses.append((*pose, float(gripper_width)))
        if len(self._poses) < self.ticks:
            return False
        newest_p, newest_q, newest_w = self._poses[-1]
        for p, q, w in self._poses:
            if np.linalg.norm(p - newest_p) > self.distance_m:
                return False
            if abs(w - newest_w) > self.gripper_m:
                return False
            if _angle(q, newest_q) > self.angle_rad:
                return False
        return True


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle between two orientations (quaternions, any norm)."""
    dot = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return 2 * math.acos(min(1.0, dot))
