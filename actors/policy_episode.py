"""One episode of a distilled student policy (the orchestrator's work in ``mode = "policy"``).

Reset the sim to the task and seed; then for each of the task's subtasks: ``policy/start``
with the episode's instruction (the text the student was trained on), the sim's success check
every ``policy_check_period_s`` of runtime until it holds or ``policy_time_limit_s`` have
passed, ``policy/stop`` (the policy then holds the arm). The outcome of a subtask is
``success`` or ``execution_failure``; the record is the MOKA episode's, with the backend named
``policy``, so the evaluation tables read it unchanged.
"""

from __future__ import annotations

import time
from pathlib import Path

from actors.episode_requests import StageFailure
from actors.episode_runner import EpisodeRunner
from moka_rt import msgs
from moka_rt.dataset.messages import SubtaskStart
from moka_rt.episode.record import AttemptRecord, EpisodeRecord, SubtaskRecord
from moka_rt.policy.messages import PolicyStart, PolicyStatus
from moka_rt.runtime import CallError

NS = 1_000_000_000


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
        for index, subtask in enumerate(info.subtasks):
            sub = SubtaskRecord(
                index=index,
                instruction=subtask.instruction,
                object_grasped=subtask.object_grasped,
                object_unattached=subtask.object_unattached,
                motion_direction=subtask.motion_direction,
            )
            record.subtasks.append(sub)
            await self._tell_recorder(
                "subtask", SubtaskStart(index=index, instruction=subtask.instruction)
            )
            rec = AttemptRecord(attempt=1)
            sub.attempts.append(rec)
            await self._act(index, record.instruction, rec)
            sub.outcome = rec.outcome
            await self._write(record, folder)
            level = "info" if rec.outcome == "success" else "warning"
            self.ctx.event(
                "attempt",
                f"subtask {index + 1}: {rec.outcome}" + (f" ({rec.reason})" if rec.reason else ""),
                level=level,
                outcome=rec.outcome,
            )
            if rec.outcome != "success":
                break

    async def _act(self, index: int, instruction: str, rec: AttemptRecord) -> None:
        """The policy acts on subtask ``index`` until the check holds or time runs out."""
        cfg = self.cfg
        clock = self.ctx.clock
        self.stage(index + 1, 1, f"subtask {index + 1}: the policy acts")
        started_wall = time.perf_counter()
        started = clock.now_ns()
        limit_ns = int(cfg.policy_time_limit_s * NS)
        try:
            await self.call(
                "policy",
                "start",
                PolicyStart(instruction=instruction, subtask=index),
                PolicyStatus,
            )
            while True:
                await clock.sleep(cfg.policy_check_period_s)
                reply = await self.call(
                    "sim", "check", msgs.SubtaskIndex(index=index), msgs.CheckReply
                )
                elapsed_ns = clock.now_ns() - started
                if reply.success:
                    rec.outcome, rec.checked = "success", True
                    break
                if elapsed_ns >= limit_ns:
                    raise StageFailure(
                        "execution_failure",
                        f"the success check was still false after {cfg.policy_time_limit_s:g} s",
                    )
        except StageFailure as exc:
            rec.outcome, rec.reason, rec.checked = exc.outcome, exc.reason, False
        except CallError as exc:
            rec.outcome, rec.reason = "execution_failure", f"{type(exc).__name__}: {exc}"
        finally:
            status = await self._stop_policy()
        rec.motion_status = "succeeded" if rec.outcome == "success" else "timeout"
        rec.timings["execute_s"] = (clock.now_ns() - started) / NS
        rec.timings["attempt_s"] = time.perf_counter() - started_wall
        rec.timings["runtime_s"] = 0.0
        if status is not None:
            rec.timings["policy_ticks"] = float(status.ticks)
            rec.timings["inference_ms"] = status.mean_inference_ms
