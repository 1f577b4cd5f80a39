"""The subtasks of one checked policy run, tick by tick: which subtask the student acts on,
when the sim's success check is due, and when a subtask ends (its check holds, its time limit
passes, the arm stands still). Pure: the policy actor feeds it each tick's pose and check.

Per tick: :meth:`SubtaskSequence.observe` with the arm's pose says whether to check now (every
``check_every`` ticks, and always before the subtask would end), :meth:`decide` with the check's
answer ends the subtask or not, and :meth:`acted` counts the tick once the student acted.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from moka_rt.policy.stopping import StillnessWindow, StoppingRules, SubtaskLimit


@dataclass(frozen=True)
class SubtaskEnd:
    """How a subtask ended: the check held (``success``) or why not."""

    index: int
    success: bool
    ticks: int
    """Ticks the student acted on it."""
    reason: str = ""


class SubtaskSequence:
    """Subtasks ``first`` .. ``first + len(limits) - 1`` in order; see the module docstring."""

    def __init__(
        self,
        first: int,
        limits: Sequence[SubtaskLimit],
        check_every: int,
        stillness: StillnessWindow,
        period_s: float,
    ) -> None:
        if check_every < 1:
            raise ValueError(f"check_every must be at least one tick, got {check_every}")
        if not limits:
            raise ValueError("a subtask sequence needs at least one subtask")
        self.first = first
        self.limits = tuple(limits)
        self.check_every = check_every
        self.stillness = stillness
        self.period_s = period_s
        self.ticks = 0
        """Ticks acted on the current subtask."""
        self.ends: list[SubtaskEnd] = []
        self._position = 0
        self._ending = ""

    @property
    def current(self) -> int | None:
        """The subtask to act on now; None once the sequence has finished."""
        return None if self.finished else self.first + self._position

    @property
    def finished(self) -> bool:
        """Every subtask succeeded, or one failed."""
        return self._position >= len(self.limits) or any(not e.success for e in self.ends)

    def observe(self, position, quaternion, gripper_width: float) -> bool:
        """This tick's pose of the arm; True when the success check is due now."""
        if self.finished:
            return False
        still = self.stillness.push(position, quaternion, gripper_width)
        limit = self.limits[self._position]
        if limit.ticks and self.ticks >= limit.ticks:
            self._ending = (
                f"the success check was still false after {limit.seconds:g} s ({limit.origin})"
            )
        elif still:
            self._ending = (
                f"the arm stood still for {self.stillness.ticks * self.period_s:g} s "
                f"(within {self.stillness.distance_m * 1e3:g} mm) and the success check was false"
            )
        else:
            self._ending = ""
        return bool(self._ending) or self.ticks % self.check_every == 0

    def decide(self, success: bool | None) -> SubtaskEnd | None:
        """The answer of this tick's check (None: no check was due); the subtask's end, if
        it ended at this tick. After a success the next subtask starts at once."""
        index = self.current
        if index is None:
            return None
        if success:
            end = SubtaskEnd(index, True, self.ticks)
        elif self._ending:
            end = SubtaskEnd(index, False, self.ticks, self._ending)
        else:
            return None
        self.ends.append(end)
        self._ending = ""
        if end.success:
            self._position += 1
            self.ticks = 0
            self.stillness.reset()
        return end

    def fail(self, reason: str) -> SubtaskEnd | None:
        """End the current subtask as failed (e.g. a sim call that failed)."""
        index = self.current
        if index is None:
            return None
        end = SubtaskEnd(index, False, self.ticks, reason)
        self.ends.append(end)
        return end

    def acted(self) -> None:
        self.ticks += 1


def checked_sequence(
    first: int,
    count: int,
    *,
    period_s: float,
    check_period_s: float,
    time_limit_s: float,
    demonstrated_s: Callable[[int], float | None],
    rules: StoppingRules,
) -> SubtaskSequence:
    """The sequence of subtasks ``first .. first + count - 1``, checked every
    ``check_period_s`` (rounded to whole ticks, at least one), each limited by ``time_limit_s``
    and by ``rules`` with its longest demonstration ``demonstrated_s(index)``."""
    limits = [
        rules.limit(period_s, time_limit_s, demonstrated_s(index))
        for index in range(first, first + count)
    ]
    check_every = max(1, round(check_period_s / period_s))
    return SubtaskSequence(first, limits, check_every, rules.stillness(period_s), period_s)
