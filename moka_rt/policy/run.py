"""One started run of the student as the ``policy`` actor keeps it: the start request, the
checked subtasks (:mod:`moka_rt.policy.sequence`), the run's counts, and the ``policy/status``
reply made from them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from moka_rt.policy.messages import PolicyStart, PolicyStatus, PolicySubtaskResult
from moka_rt.policy.sequence import SubtaskSequence


@dataclass
class PolicyRun:
    start: PolicyStart
    sequence: SubtaskSequence | None
    """The checked subtasks (None: act on ``start.subtask`` until stopped)."""
    reset_pending: bool
    """The sim is still to be reset (at the run's first tick)."""
    ticks: int = 0
    """Ticks the student acted on."""
    capture_failures: int = 0
    inference_ms: list[float] = field(default_factory=list)

    @property
    def subtask(self) -> int:
        """The subtask the student acts on now (the last one once the sequence finished)."""
        current = self.sequence.current if self.sequence is not None else None
        if current is not None:
            return current
        ends = self.sequence.ends if self.sequence is not None else []
        return ends[-1].index if ends else self.start.subtask

    def status(self, running: bool, period_s: float) -> PolicyStatus:
        ends = self.sequence.ends if self.sequence is not None else []
        return PolicyStatus(
            running=running,
            instruction=self.start.instruction,
            ticks=self.ticks,
            mean_inference_ms=float(np.mean(self.inference_ms)) if self.inference_ms else 0.0,
            subtask=self.subtask,
            results=[
                PolicySubtaskResult(
                    index=end.index,
                    success=end.success,
                    ticks=end.ticks,
                    runtime_s=round(end.ticks * period_s, 6),
                    reason=end.reason,
                )
                for end in ends
            ],
            capture_failures=self.capture_failures,
        )
