"""The no-hierarchy ablation of MOKA (``orchestrator.hierarchy = false``): one VLM query plans
the subtasks and chooses every subtask's keypoints and waypoints at once, on an image with the
marks of every object in the scene (``P``, ``Q``, ``R``, ... one letter per object).

The first query's steps are the episode's plan; a subtask's first attempt uses the latest
query's step for it, a retry takes a fresh frame, marks every object again and asks the whole
query again, using the step of the subtask being retried. What follows the reply (lifting,
judging, grasping, execution, the check) is the same as with the hierarchy.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from moka_rt import msgs
from moka_rt.runtime import CallError


class SingleQueryFailure(Exception):
    """The single query failed: ``outcome`` (``reasoning_failure``/``execution_failure``) and
    the reason."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


@dataclass
class SingleView:
    """One single query: the marks it was asked on, each subtask's ground truth as of that
    image (simulation; else empty) and the answer."""

    marks: msgs.MarksReply
    truths: list[msgs.GroundTruth]
    answer: msgs.SingleAnswer
    marks_s: float
    """Wall time of the marks request."""
    query_s: float
    """Wall time of the reasoning goal (the VLM's wait and the actor's own work)."""
    charged: bool = False
    """Its timings were counted in an attempt's."""


class SingleQueryPlanner:
    """Asks ``reasoning/single`` over every object's marks and hands out each subtask's step.

    ``call(actor, method, request, reply_type, timeout)`` and ``goal(actor, method, request,
    result_type, timeout)`` are the episode runner's request helpers; ``objects`` the names to
    mark (the sim's task objects when empty); ``judge`` whether to fetch ground truths.
    """

    def __init__(
        self,
        call: Callable[..., Awaitable[Any]],
        goal: Callable[..., Awaitable[Any]],
        *,
        instruction: str,
        objects: list[str],
        judge: bool,
        marks_timeout_s: float,
        query_timeout_s: float,
    ) -> None:
        self._call = call
        self._goal = goal
        self.instruction = instruction
        self.objects = objects
        self.judge = judge
        self.marks_timeout_s = marks_timeout_s
        self.query_timeout_s = query_timeout_s
        self.latest: SingleView | None = None

    async def ask(self) -> SingleView:
        """Mark every object on a fresh frame and ask the single query."""
        objects = self.objects or await self._task_objects()
        t = time.perf_counter()
        try:
            marks = await self._call(
                "perception",
                "marks",
                msgs.MarksRequest(objects=objects),
                msgs.MarksReply,
                self.marks_timeout_s,
            )
        except CallError as exc:
            raise SingleQueryFailure("execution_failure", f"perception: {exc}") from exc
        if not marks.markset.marks:
            raise SingleQueryFailure(
                "execution_failure", f"none of the objects is visible: {', '.join(objects)}"
            )
        marks_s = time.perf_counter() - t
        truths = await self._truths() if self.judge else []
        t = time.perf_counter()
        answer = await self._goal(
            "reasoning",
            "single",
            msgs.SingleQuery(
                instruction=self.instruction,
                annotated_png=marks.annotated_png,
                markset=marks.markset,
                intrinsics=marks.frame.intrinsics,
                extrinsics=marks.frame.extrinsics,
                ground_truths=truths,
            ),
            msgs.SingleAnswer,
            self.query_timeout_s,
        )
        self.latest = SingleView(marks, truths, answer, marks_s, time.perf_counter() - t)
        return self.latest

    async def step(
        self, index: int, attempt: int
    ) -> tuple[SingleView, msgs.SingleStep, msgs.GroundTruth | None]:
        """The view and step for subtask ``index``: the latest query's on the first attempt,
        a fresh query's on a retry. Raises :class:`SingleQueryFailure` when the answer has no
        such step."""
        view = self.latest if attempt == 1 and self.latest is not None else await self.ask()
        if view.answer.error:
            raise SingleQueryFailure("reasoning_failure", f"single query: {view.answer.error}")
        if index >= len(view.answer.steps):
            raise SingleQueryFailure(
                "reasoning_failure",
                f"the single query's answer has {len(view.answer.steps)} subtasks, "
                f"no subtask {index + 1}",
            )
        truth = view.truths[index] if index < len(view.truths) else None
        return view, view.answer.steps[index], truth

    async def _task_objects(self) -> list[str]:
        """The scene's objects, as an open-vocabulary detector would list them: the parts the
        task acts on (e.g. the cabinet's ``drawer``) first, then every other object."""
        info = await self._call("sim", "task", msgs.Empty(), msgs.TaskInfo, None)
        names = [
            name for s in info.subtasks for name in (s.object_grasped, s.object_unattached) if name
        ] + list(info.objects)
        if not names:
            raise SingleQueryFailure(
                "execution_failure",
                "no objects to mark: set orchestrator.objects (the sim lists none)",
            )
        return list(dict.fromkeys(names))

    async def _truths(self) -> list[msgs.GroundTruth]:
        try:
            info = await self._call("sim", "task", msgs.Empty(), msgs.TaskInfo, None)
            return [
                await self._call(
                    "sim", "ground_truth", msgs.SubtaskIndex(index=i), msgs.GroundTruth, None
                )
                for i in range(len(info.subtasks))
            ]
        except CallError:
            return []
