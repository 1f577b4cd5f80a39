"""One episode of a distilled student policy (the orchestrator's work in ``mode = "policy"``).

Reset the sim to the task and seed, then one ``policy/start`` for all of the task's subtasks
with the episode's instruction (the text the student was trained on): the policy actor resets
the sim again at its first tick, checks each subtask every ``policy_check_period_s``, moves on
when the check holds and fails a subtask after ``policy_time_limit_s`` (or sooner: see its
``demonstration_factor`` and ``still_s``). Every decision is the policy's at a control tick, so
a lockstep episode is reproducible; here ``policy/status`` is polled once per check period and
each subtask's end becomes its record. The outcome of a subtask is ``success`` or
``execution_failure``; the record is the MOKA episode's, with the backend named ``policy``, so
the evaluation tables read it unchanged.
"""

from __future__ import annotations

import time
from pathlib import Path

from actors.episode_runner import EpisodeRunner
from moka_rt import msgs
from moka_rt.dataset.messages import SubtaskStart
from moka_rt.episode.record import AttemptRecord, EpisodeRecord, SubtaskRecord
from moka_rt.policy.messages import PolicyStart, PolicyStatus, PolicySubtaskResult
from moka_rt.runtime import CallError


class PolicyEpisodeRunner(EpisodeRunner):
    """Runs one policy episode; see the module docstring."""

    async def neutral(self, safe_z: float = 0.0) -> msgs.MotionResult:
        """There is no controller: at rest means the policy stopped and holding the arm."""
        await self._stop_policy()
        return msgs.MotionResult(status="succeeded")

    async def _stop_policy(self) -> PolicyStatus | None:
        try:
            return await self.call("policy", "stop", msgs.Empty(), PolicyStatus)
        except CallError as exc:
            self.ctx.log.warning("could not stop the policy: %s", exc)
            return None

    async def _episode(self, record: EpisodeRecord, folder: Path) -> None:
        info = await self.call("sim", "task", msgs.Empty(), msgs.TaskInfo)
        record.vlm_backend, record.vlm_model = "policy", "student"
        record.plan = list(info.subtasks)
        cfg = self.cfg
        start = PolicyStart(
            instruction=record.instruction,
            subtask=0,
            subtasks=len(info.subtasks),
            check_period_s=cfg.policy_check_period_s,
            time_limit_s=cfg.policy_time_limit_s,
            reset=True,
            task=info.task,
            seed=info.seed,
        )
        wall = time.perf_counter()
        await self._begin_subtask(record, info, 0)
        ended = 0
        try:
            status = await self.call("policy", "start", start, PolicyStatus)
            while True:
                for result in status.results[ended:]:
                    ended += 1
                    now = time.perf_counter()
                    await self._end_subtask(record, folder, result, status, now - wall)
                    wall = now
                    if result.success and result.index + 1 < len(info.subtasks):
                        await self._begin_subtask(record, info, result.index + 1)
                if not status.running:
                    break
                await self.ctx.clock.sleep(max(cfg.policy_check_period_s, 0.05))
                status = await self.call("policy", "status", msgs.Empty(), PolicyStatus)
        except CallError as exc:
            await self._stop_policy()
            reason = f"{type(exc).__name__}: {exc}"
            await self._unfinished(record, folder, reason, time.perf_counter() - wall)
            return
        if record.subtasks[-1].outcome == "":
            reason = "the policy stopped before the subtask ended"
            await self._unfinished(record, folder, reason, time.perf_counter() - wall)

    async def _begin_subtask(self, record: EpisodeRecord, info: msgs.TaskInfo, index: int) -> None:
        subtask = info.subtasks[index]
        record.subtasks.append(
            SubtaskRecord(
                index=index,
                instruction=subtask.instruction,
                object_grasped=subtask.object_grasped,
                object_unattached=subtask.object_unattached,
                motion_direction=subtask.motion_direction,
                attempts=[AttemptRecord(attempt=1)],
            )
        )
        self.stage(index + 1, 1, f"subtask {index + 1}: the policy acts")
        await self._tell_recorder(
            "subtask", SubtaskStart(index=index, instruction=subtask.instruction)
        )

    async def _end_subtask(
        self,
        record: EpisodeRecord,
        folder: Path,
        result: PolicySubtaskResult,
        status: PolicyStatus,
        wall_s: float,
    ) -> None:
        sub = record.subtasks[-1]
        rec = sub.attempts[-1]
        rec.outcome = "success" if result.success else "execution_failure"
        rec.reason, rec.checked = result.reason, result.success
        rec.motion_status = "succeeded" if result.success else "timeout"
        rec.timings["execute_s"] = result.runtime_s
        rec.timings["attempt_s"] = wall_s
        rec.timings["runtime_s"] = 0.0
        rec.timings["policy_ticks"] = float(result.ticks)
        rec.timings["inference_ms"] = status.mean_inference_ms
        sub.outcome = rec.outcome
        await self._write(record, folder)
        self.ctx.event(
            "attempt",
            f"subtask {sub.index + 1}: {rec.outcome}" + (f" ({rec.reason})" if rec.reason else ""),
            level="info" if result.success else "warning",
            outcome=rec.outcome,
        )

    async def _unfinished(
        self, record: EpisodeRecord, folder: Path, reason: str, wall_s: float
    ) -> None:
        sub = record.subtasks[-1]
        result = PolicySubtaskResult(
            index=sub.index, success=False, ticks=0, runtime_s=0.0, reason=reason
        )
        await self._end_subtask(record, folder, result, PolicyStatus(running=False), wall_s)
