"""The episode runner's request helpers: stages announced as events and goal progress, calls
and goals with the orchestrator's timeouts (a goal cancelled when its wait ends), the recorder
told what happens, and the neutral pose."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from actors.single_query import SingleQueryPlanner
from moka_rt import msgs
from moka_rt.dataset.messages import RecorderStatus
from moka_rt.runtime import ActorContext, CallError, GoalContext, GoalError, Subscription


class StageFailure(Exception):
    """A stage of an attempt failed: ``outcome`` is the attempt's outcome."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class EpisodeRequests:
    """The state of one episode and the requests its stages make."""

    def __init__(
        self,
        ctx: ActorContext,
        config: Any,
        states: Subscription[msgs.RobotState],
        goal: GoalContext | None,
    ) -> None:
        self.ctx = ctx
        self.cfg = config
        self.states = states
        self.goal = goal
        self.holding = ""
        self.last_safe_z = 0.0
        """Safe height of the last planned path (0 before the first)."""
        self.held_grasp: Any = None
        self.held_view: tuple[msgs.MarksReply, msgs.GroundTruth | None] | None = None
        self._next_view: tuple[msgs.MarksReply, msgs.GroundTruth | None] | None = None
        self.video_frames: list[np.ndarray] = []
        self._video_task: asyncio.Task[None] | None = None
        self.single: SingleQueryPlanner | None = None
        """The no-hierarchy ablation's planner (``hierarchy = false``), else None."""

    # -- helpers -------------------------------------------------------------------------------

    def stage(self, subtask: int, attempt: int, text: str) -> None:
        self.ctx.event("stage", text, subtask=subtask, attempt=attempt)
        if self.goal is not None:
            self.goal.progress(msgs.EpisodeProgress(subtask=subtask, attempt=attempt, stage=text))

    async def call(
        self, actor: str, method: str, request: Any, reply_type: type, timeout: float | None = None
    ) -> Any:
        return await self.ctx.call(
            actor, method, request, reply_type, timeout=timeout or self.cfg.call_timeout_s
        )

    async def goal_result(
        self, actor: str, method: str, request: Any, result_type: type, timeout: float
    ) -> Any:
        handle = await self.ctx.start_goal(
            actor, method, request, result_type=result_type, timeout=self.cfg.call_timeout_s
        )
        try:
            return await handle.result(timeout=timeout)
        except (GoalError, asyncio.CancelledError):
            if not handle.done:
                try:
                    await handle.cancel(timeout=5.0)
                except (CallError, GoalError):
                    self.ctx.log.warning("could not cancel %s/%s", actor, method)
            raise

    async def _tell_recorder(self, method: str, request: Any) -> None:
        """``recorder/<method>`` when a recorder is configured; a failure is only logged."""
        if not self.cfg.recorder:
            return
        try:
            await self.call(
                self.cfg.recorder,
                method,
                request,
                RecorderStatus,
                timeout=self.cfg.recorder_timeout_s,
            )
        except CallError as exc:
            self.ctx.log.warning("recorder/%s failed: %s", method, exc)

    async def neutral(self, safe_z: float = 0.0) -> msgs.MotionResult:
        return await self.goal_result(
            "controller",
            "neutral",
            msgs.NeutralRequest(safe_z=safe_z),
            msgs.MotionResult,
            self.cfg.execute_timeout_s,
        )
