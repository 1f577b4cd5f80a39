"""One MOKA episode as a sequence of requests to the other actors (the orchestrator's work).

Every stage is a call or a goal with a timeout; a failure becomes the subtask attempt's outcome
with its reason, never an exception out of the episode. The arm is sent to rest (neutral pose)
at the end, whatever happened.
"""

from __future__ import annotations

import time
from pathlib import Path

import msgspec

from actors.episode_attempt import EpisodeAttempts
from actors.episode_media import EpisodeMedia
from actors.episode_requests import StageFailure
from actors.single_query import SingleQueryFailure, SingleQueryPlanner
from moka_rt import msgs
from moka_rt.dataset.messages import BeginEpisode, EndEpisode, SubtaskStart
from moka_rt.episode.record import (
    AttemptRecord,
    EpisodeRecord,
    SubtaskRecord,
    write_atomic,
)
from moka_rt.runtime import CallError, GoalError


class EpisodeRunner(EpisodeAttempts, EpisodeMedia):
    """Runs one episode; see the module docstring."""

    # -- the episode ---------------------------------------------------------------------------

    async def run(self, req: msgs.EpisodeRequest) -> tuple[EpisodeRecord, Path]:
        started = time.time()
        if req.task or req.seed >= 0:
            info = await self.call(
                "sim",
                "reset",
                msgs.ResetRequest(task=req.task, seed=req.seed),
                msgs.TaskInfo,
                timeout=60.0,
            )
        else:
            info = await self.call("sim", "task", msgs.Empty(), msgs.TaskInfo)
        instruction = req.instruction or info.instruction
        self.task, self.seed = info.task, info.seed
        folder = self._folder(req, info)
        record = EpisodeRecord(
            task=info.task,
            seed=info.seed,
            instruction=instruction,
            clock=self.ctx.clock.mode,
            started_unix=started,
            config=msgspec.to_builtins(self.cfg),
        )
        self.ctx.event(
            "episode",
            f"episode {info.task} seed {info.seed}: {instruction!r}",
            task=info.task,
            seed=info.seed,
        )
        await self._tell_recorder(
            "begin", BeginEpisode(task=info.task, instruction=instruction, seed=info.seed)
        )
        try:
            await self._episode(record, folder)
        except (CallError, GoalError, TimeoutError, StageFailure) as exc:
            record.outcome = record.outcome or f"aborted: {exc}"
            self.ctx.event("episode", f"episode aborted: {exc}", level="error")
        finally:
            await self._stop_video()
            try:
                await self.neutral()
            except (CallError, GoalError, TimeoutError) as exc:
                self.ctx.log.warning("could not bring the arm to rest: %s", exc)
        record.success = (
            bool(record.subtasks)
            and all(s.outcome == "success" for s in record.subtasks)
            and len(record.subtasks) == len(record.plan)
        )
        record.outcome = record.outcome or ("success" if record.success else "failure")
        await self._tell_recorder("end", EndEpisode(success=record.success))
        record.duration_s = time.time() - started
        await self._write(record, folder)
        verdict = "SUCCESS" if record.success else "FAILURE"
        self.ctx.event(
            "outcome",
            f"{verdict}: {record.task} seed {record.seed} ({record.duration_s:.1f} s) -> {folder}",
            level="info" if record.success else "warning",
            success=record.success,
            folder=str(folder),
        )
        return record, folder

    def _folder(self, req: msgs.EpisodeRequest, info: msgs.TaskInfo) -> Path:
        root = Path(req.output_dir or self.cfg.output_dir)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = root / f"{info.task}-seed{info.seed}-{stamp}"
        folder, n = base, 1
        while folder.exists():
            n += 1
            folder = base.with_name(f"{base.name}-{n}")
        folder.mkdir(parents=True)
        return folder

    async def _episode(self, record: EpisodeRecord, folder: Path) -> None:
        from moka_rt.perception import encode_png

        self.stage(0, 0, "neutral pose")
        result = await self.neutral()
        if result.status != "succeeded":
            raise StageFailure("execution_failure", f"neutral pose: {result.reason}")
        frame = await self.call("sim", "capture", msgs.CaptureRequest(), msgs.CameraFrame)
        png = encode_png(frame.rgb.to_numpy())
        write_atomic(folder / "plan_input.png", png)
        record.plan_image = "plan_input.png"
        self._start_video()
        if self.cfg.hierarchy:
            self.stage(0, 0, "planning (high-level query)")
            plan = await self.goal_result(
                "reasoning",
                "plan",
                msgs.PlanRequest(instruction=record.instruction, image_png=png),
                msgs.PlanAnswer,
                self.cfg.plan_timeout_s,
            )
            record.vlm_backend, record.vlm_model = plan.backend, plan.model
            record.plan_text, record.plan_error = plan.text, plan.error
            record.plan = plan.subtasks
        else:
            plan = await self._single_plan(record, folder)
        if plan.error:
            record.outcome = "reasoning_failure"
            raise StageFailure("reasoning_failure", f"plan: {plan.error}")
        self.ctx.event(
            "plan",
            "plan: "
            + " | ".join(f"({i + 1}) {s.instruction}" for i, s in enumerate(plan.subtasks)),
            subtasks=len(plan.subtasks),
        )
        for index, subtask in enumerate(plan.subtasks):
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
            nxt = plan.subtasks[index + 1] if index + 1 < len(plan.subtasks) else None
            keep = bool(
                subtask.object_grasped
                and nxt is not None
                and nxt.object_grasped == subtask.object_grasped
            )
            for attempt in range(1, self.cfg.attempts + 1):
                rec = AttemptRecord(attempt=attempt)
                sub.attempts.append(rec)
                await self._attempt(index, subtask, rec, folder, keep, nxt)
                sub.outcome = rec.outcome
                await self._write(record, folder)
                if rec.outcome == "success":
                    break
                if self.holding or (keep and rec.grasp is not None):
                    await self._put_down()
                self.holding = ""
                self.held_view = self.held_grasp = None
            if sub.outcome != "success":
                self.ctx.event(
                    "subtask",
                    f"subtask {index + 1} failed after "
                    f"{len(sub.attempts)} attempts: {sub.attempts[-1].reason}",
                    level="warning",
                )
                break

    async def _single_plan(self, record: EpisodeRecord, folder: Path) -> msgs.PlanAnswer:
        """The no-hierarchy ablation: one query on every object's marks gives the plan and each
        subtask's first reply."""
        self.stage(0, 0, "single query (plan and every motion, no hierarchy)")
        self.single = SingleQueryPlanner(
            self.call,
            self.goal_result,
            instruction=record.instruction,
            objects=list(self.cfg.objects),
            judge=self.cfg.judge,
            marks_timeout_s=self.cfg.marks_timeout_s,
            query_timeout_s=self.cfg.plan_timeout_s,
        )
        try:
            view = await self.single.ask()
        except SingleQueryFailure as exc:
            raise StageFailure(exc.outcome, exc.reason) from exc
        write_atomic(folder / "single_query_marks.png", view.marks.annotated_png)
        record.plan_image = "single_query_marks.png"
        answer = view.answer
        record.vlm_backend, record.vlm_model = answer.backend, answer.model
        record.plan_text, record.plan_error = answer.text, answer.error
        record.plan = [step.subtask for step in answer.steps]
        return msgs.PlanAnswer(
            subtasks=record.plan,
            text=answer.text,
            attempts=answer.attempts,
            backend=answer.backend,
            model=answer.model,
            latency_s=answer.latency_s,
            error=answer.error,
        )
