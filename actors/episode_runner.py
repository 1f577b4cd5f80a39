"""One MOKA episode as a sequence of requests to the other actors (the orchestrator's work).

Every stage is a call or a goal with a timeout; a failure becomes the subtask attempt's outcome
with its reason, never an exception out of the episode. The arm is sent to rest (neutral pose)
at the end, whatever happened.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from actors.single_query import SingleQueryFailure, SingleQueryPlanner
from moka_rt import msgs
from moka_rt.dataset.messages import BeginEpisode, EndEpisode, RecorderStatus, SubtaskStart
from moka_rt.episode.record import (
    AttemptRecord,
    EpisodeRecord,
    SubtaskRecord,
    save_episode,
    write_atomic,
)
from moka_rt.runtime import ActorContext, CallError, GoalContext, GoalError, Subscription


class StageFailure(Exception):
    """A stage of an attempt failed: ``outcome`` is the attempt's outcome."""

    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class EpisodeRunner:
    """Runs one episode; see the module docstring."""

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

    # -- one attempt ---------------------------------------------------------------------------

    async def _attempt(
        self,
        index: int,
        subtask: msgs.PlannedSubtask,
        rec: AttemptRecord,
        folder: Path,
        keep_holding: bool,
        next_subtask: msgs.PlannedSubtask | None = None,
    ) -> None:
        t_start = time.perf_counter()
        timings = rec.timings
        try:
            await self._attempt_stages(
                index, subtask, rec, folder, keep_holding, timings, next_subtask
            )
        except StageFailure as exc:
            rec.outcome, rec.reason = exc.outcome, exc.reason
        except (CallError, GoalError, TimeoutError) as exc:
            rec.outcome, rec.reason = "execution_failure", f"{type(exc).__name__}: {exc}"
        timings["attempt_s"] = time.perf_counter() - t_start
        own = sum(timings.get(k, 0.0) for k in ("marks_s", "lifting_s", "grasp_s", "planning_s"))
        timings["runtime_s"] = own + timings.get("reasoning_overhead_s", 0.0)
        level = "info" if rec.outcome == "success" else "warning"
        self.ctx.event(
            "attempt",
            f"subtask {index + 1} attempt {rec.attempt}: {rec.outcome}"
            + (f" ({rec.reason})" if rec.reason else ""),
            level=level,
            outcome=rec.outcome,
        )

    async def _attempt_stages(
        self,
        index: int,
        subtask: msgs.PlannedSubtask,
        rec: AttemptRecord,
        folder: Path,
        keep_holding: bool,
        timings: dict[str, float],
        next_subtask: msgs.PlannedSubtask | None = None,
    ) -> None:
        from moka_rt.episode.lifting import DepthFrame, LiftingConfig, lift_affordance
        from moka_rt.motion.clearance import safe_height_from_depth
        from moka_rt.perception import decode_png, draw_affordance, encode_png, project
        from moka_rt.perception.errors import PerceptionError

        k, a = index + 1, rec.attempt
        held = bool(self.holding and self.holding == subtask.object_grasped)
        if not held:
            self.stage(k, a, f"subtask {k}: neutral pose")
            result = await self.neutral(self.last_safe_z)
            if result.status != "succeeded":
                raise StageFailure("execution_failure", f"neutral pose: {result.reason}")
        if self.single is not None:
            marks, truth, subtask, reply_text = await self._single_reply(
                index, rec, timings, keep_holding
            )
        else:
            marks, truth, reply_text = await self._motion_reply(
                index, subtask, rec, keep_holding, timings, next_subtask, held
            )
        rec.marks_image = f"subtask{k}_attempt{a}_marks.png"
        write_atomic(folder / rec.marks_image, marks.annotated_png)
        reply = rec.reply
        if reply is None:
            raise StageFailure("reasoning_failure", "no reply")

        t = time.perf_counter()
        frame = DepthFrame.from_msg(marks.frame)
        masks = {m.name: m.mask.to_numpy().astype(bool) for m in marks.masks}
        lifting = LiftingConfig(
            above_offset=self.cfg.above_offset,
            approach_distance=self.cfg.approach_distance,
            follow_distance=self.cfg.follow_distance,
            waypoint_mode=self.cfg.waypoint_mode,
        )
        try:
            affordance = lift_affordance(
                reply,
                marks.markset,
                masks,
                frame,
                config=lifting,
                rng=np.random.default_rng([index, rec.attempt]),
                release=not keep_holding,
            )
        except PerceptionError as exc:
            raise StageFailure("reasoning_failure", f"lifting the reply: {exc}") from exc
        rec.points = {
            name: getattr(affordance, name).tolist()
            for name in ("grasp", "function", "target", "pre_contact", "post_contact")
            if getattr(affordance, name) is not None
        }
        timings["lifting_s"] = time.perf_counter() - t
        pixels = {
            name: tuple(project(getattr(affordance, name), frame.intrinsics, frame.extrinsics))
            for name in ("pre_contact", "post_contact")
            if getattr(affordance, name) is not None
        }
        picture = draw_affordance(
            decode_png(marks.annotated_png),
            marks.markset,
            reply,
            waypoint_pixels=pixels,
            caption=subtask.instruction,
        )
        rec.affordance_image = f"subtask{k}_attempt{a}_affordance.png"
        write_atomic(folder / rec.affordance_image, encode_png(picture))

        misjudged = await self._judge(index, reply, affordance, marks, rec, truth)
        if misjudged and not self.cfg.execute_misjudged:
            raise StageFailure(
                "reasoning_failure",
                "reply misses the ground truth: " + "; ".join(rec.judged_problems),
            )

        grasp = None
        if subtask.object_grasped:
            t = time.perf_counter()
            grasp = await self._grasp(subtask, affordance, marks, held, rec)
            timings["grasp_s"] = time.perf_counter() - t

        t = time.perf_counter()
        path = self._path(affordance, grasp, held, frame, safe_height_from_depth)
        timings["planning_s"] = time.perf_counter() - t
        self.stage(k, a, f"subtask {k}: executing {len(path)} poses")
        t = time.perf_counter()
        from moka_rt.motion.wire import path_to_msgs

        result = await self.goal_result(
            "controller",
            "execute",
            msgs.ExecuteRequest(path=path_to_msgs(path), label=f"subtask {k}"),
            msgs.MotionResult,
            self.cfg.execute_timeout_s,
        )
        timings["execute_s"] = time.perf_counter() - t
        rec.motion_status, rec.motion_reason = result.status, result.reason
        if result.status != "succeeded":
            raise StageFailure("execution_failure", f"motion {result.status}: {result.reason}")
        self.holding = subtask.object_grasped if (grasp is not None and keep_holding) else ""
        if self.holding:
            self.held_grasp = grasp
            self.held_view = self._next_view

        self.stage(k, a, f"subtask {k}: checking ({self.cfg.check})")
        t = time.perf_counter()
        success = await self._check(index, subtask, marks, rec)
        timings["check_s"] = time.perf_counter() - t
        rec.checked = success
        if misjudged:
            raise StageFailure(
                "reasoning_failure",
                "reply misses the ground truth: " + "; ".join(rec.judged_problems),
            )
        if not success:
            self.holding = ""
            raise StageFailure("execution_failure", "the subtask's success check is false")
        rec.outcome = "success"
        if self.cfg.examples_dir and self.single is None:
            self._save_example(index, subtask, marks, reply_text)

    async def _motion_reply(
        self,
        index: int,
        subtask: msgs.PlannedSubtask,
        rec: AttemptRecord,
        keep_holding: bool,
        timings: dict[str, float],
        next_subtask: msgs.PlannedSubtask | None,
        held: bool,
    ) -> tuple[msgs.MarksReply, msgs.GroundTruth | None, str]:
        """Marks of the subtask's objects and the low-level query on them (with the hierarchy):
        the marks, the ground truth as of their image when it is older than now, the reply's
        text; the validated reply goes to ``rec.reply``."""
        k, a = index + 1, rec.attempt
        view = self.held_view if held else None
        t = time.perf_counter()
        if view is not None:
            # The tool is in the hand, which hides it from the top camera: use the marks taken
            # before it was grasped (the tool's points are rigid in the hand since then).
            self.stage(
                k, a, f"subtask {k}: marks from before the grasp of {subtask.object_grasped}"
            )
            marks, truth = view
        else:
            self.stage(
                k,
                a,
                f"subtask {k}: marks for {subtask.object_grasped or '-'} / "
                f"{subtask.object_unattached or '-'}",
            )
            marks = await self._marks(subtask)
            truth = None
        timings["marks_s"] = time.perf_counter() - t
        self._next_view = None
        if keep_holding and next_subtask is not None:
            # Marks for the next subtask now, while the tool still lies in view.
            t = time.perf_counter()
            self._next_view = (await self._marks(next_subtask), await self._ground_truth(index + 1))
            timings["marks_s"] += time.perf_counter() - t
        self.stage(k, a, f"subtask {k}: motion query")
        t = time.perf_counter()
        answer = await self.goal_result(
            "reasoning",
            "motion",
            msgs.MotionQuery(
                subtask_index=index,
                subtask=subtask,
                annotated_png=marks.annotated_png,
                markset=marks.markset,
                intrinsics=marks.frame.intrinsics,
                extrinsics=marks.frame.extrinsics,
                task=self.task,
                seed=self.seed,
                ground_truth=truth,
            ),
            msgs.MotionAnswer,
            self.cfg.motion_timeout_s,
        )
        elapsed = time.perf_counter() - t
        timings["vlm_s"] = answer.latency_s
        timings["reasoning_overhead_s"] = max(0.0, elapsed - answer.latency_s)
        rec.reply_text, rec.reasoning_attempts = answer.text, answer.attempts
        if answer.error or answer.reply is None:
            raise StageFailure("reasoning_failure", answer.error or "no reply")
        rec.reply = answer.reply
        return marks, truth, answer.text

    async def _single_reply(
        self, index: int, rec: AttemptRecord, timings: dict[str, float], keep_holding: bool
    ) -> tuple[msgs.MarksReply, msgs.GroundTruth | None, msgs.PlannedSubtask, str]:
        """Subtask ``index``'s step of the single query (a fresh query on a retry)."""
        assert self.single is not None
        k, a = index + 1, rec.attempt
        self.stage(k, a, f"subtask {k}: " + ("single query's step" if a == 1 else "single query"))
        try:
            view, step, truth = await self.single.step(index, a)
        except SingleQueryFailure as exc:
            raise StageFailure(exc.outcome, exc.reason) from exc
        if not view.charged:
            view.charged = True
            timings["marks_s"] = view.marks_s
            timings["vlm_s"] = view.answer.latency_s
            timings["reasoning_overhead_s"] = max(0.0, view.query_s - view.answer.latency_s)
        rec.reply_text, rec.reasoning_attempts = view.answer.text, view.answer.attempts
        rec.reply = step.reply
        # A tool kept in the hand for the next subtask: that step's points are on this image,
        # taken before the grasp (like the hierarchy's marks of the next subtask).
        self._next_view = (view.marks, None) if keep_holding else None
        return view.marks, truth, step.subtask, view.answer.text

    def _save_example(
        self, index: int, subtask: msgs.PlannedSubtask, marks: msgs.MarksReply, reply_text: str
    ) -> None:
        from moka_rt.reasoning.examples import Example, ExampleStore

        ExampleStore(self.cfg.examples_dir).save(
            Example(
                image_png=marks.annotated_png,
                subtask=subtask,
                reply_text=reply_text,
                task=self.task,
                seed=self.seed,
                subtask_index=index,
                markset=marks.markset,
            )
        )

    async def _put_down(self) -> None:
        """Open the hand where it is and move up: a retry starts again from the tool lying in
        view, not from a tool half hidden in the hand."""
        state = self.states.latest()
        if state is None:
            return
        from moka_rt.motion.pose import yaw_from_quaternion

        pos = list(state.ee_position)
        yaw = float(yaw_from_quaternion(np.array(state.ee_quaternion)))
        path = [
            msgs.PathPoseMsg(position=pos, yaw=yaw, gripper=0.08, phase="release", settle_s=0.8),
            msgs.PathPoseMsg(
                position=[pos[0], pos[1], pos[2] + 0.1], yaw=yaw, gripper=0.08, phase="retreat"
            ),
        ]
        try:
            await self.goal_result(
                "controller",
                "execute",
                msgs.ExecuteRequest(path=path, label="put the tool down"),
                msgs.MotionResult,
                self.cfg.execute_timeout_s,
            )
        except (CallError, GoalError) as exc:
            self.ctx.log.warning("could not put the tool down: %s", exc)

    async def _marks(self, subtask: msgs.PlannedSubtask) -> msgs.MarksReply:
        try:
            return await self.call(
                "perception",
                "marks",
                msgs.MarksRequest(
                    object_grasped=subtask.object_grasped,
                    object_unattached=subtask.object_unattached,
                ),
                msgs.MarksReply,
                timeout=self.cfg.marks_timeout_s,
            )
        except CallError as exc:
            text = str(exc)
            if "(unknown)" in text or "ObjectNotFound" in text:
                # The plan names an object the scene does not have: the VLM's mistake.
                raise StageFailure("reasoning_failure", f"perception: {exc}") from exc
            if "not visible" in text or "MaskTooSmall" in text:
                # It was there and is gone or hidden now: the execution moved it.
                raise StageFailure("execution_failure", f"perception: {exc}") from exc
            raise

    async def _ground_truth(self, index: int) -> msgs.GroundTruth | None:
        """The simulator's ground truth of subtask ``index`` now (None on a real robot)."""
        if not self.cfg.judge:
            return None
        try:
            return await self.call(
                "sim", "ground_truth", msgs.SubtaskIndex(index=index), msgs.GroundTruth
            )
        except CallError as exc:
            self.ctx.log.info("no ground truth: %s", exc)
            return None

    async def _check(
        self, index: int, subtask: msgs.PlannedSubtask, marks: msgs.MarksReply, rec: AttemptRecord
    ) -> bool:
        """The simulator's predicate, or a VLM's yes/no on the before and after images."""
        if self.cfg.check == "sim":
            reply = await self.call("sim", "check", msgs.SubtaskIndex(index=index), msgs.CheckReply)
            return reply.success
        from moka_rt.perception import encode_png

        if not self.holding:
            await self.neutral(self.last_safe_z)
        after = await self.call("sim", "capture", msgs.CaptureRequest(), msgs.CameraFrame)
        answer = await self.goal_result(
            "reasoning",
            "check",
            msgs.CheckQuery(
                subtask_index=index,
                instruction=subtask.instruction,
                before_png=encode_png(marks.frame.rgb.to_numpy()),
                after_png=encode_png(after.rgb.to_numpy()),
            ),
            msgs.CheckAnswer,
            self.cfg.motion_timeout_s,
        )
        rec.timings["check_vlm_s"] = answer.latency_s
        if answer.error:
            raise StageFailure("execution_failure", f"VLM check failed: {answer.error}")
        rec.check_reason = answer.reason
        return answer.success

    async def _judge(
        self,
        index: int,
        reply: msgs.MotionReply,
        affordance: Any,
        marks: msgs.MarksReply,
        rec: AttemptRecord,
        truth: msgs.GroundTruth | None = None,
    ) -> bool:
        """Judge the reply against the ground truth as of its image (``truth`` when the image
        is older than now)."""
        if not self.cfg.judge:
            return False
        from moka_rt.episode.judge import judge_reply
        from moka_rt.sim.wire import ground_truth_affordance

        gt = truth or await self._ground_truth(index)
        if gt is None:
            return False
        rec.judged_problems = judge_reply(
            reply,
            affordance,
            ground_truth_affordance(gt),
            marks.markset,
            np.asarray(marks.frame.intrinsics),
            np.asarray(marks.frame.extrinsics),
        )
        if rec.judged_problems:
            self.ctx.event(
                "judge",
                "reply misses the ground truth: " + "; ".join(rec.judged_problems),
                level="warning",
            )
        return bool(rec.judged_problems)

    async def _grasp(
        self,
        subtask: msgs.PlannedSubtask,
        affordance: Any,
        marks: msgs.MarksReply,
        held: bool,
        rec: AttemptRecord,
    ) -> Any:
        from moka_rt.grasping.grasp import Grasp
        from moka_rt.motion.pose import yaw_from_quaternion

        if held and self.held_grasp is not None and self.held_view is not None:
            # The marks were taken before the grasp: the tool's points are relative to it.
            g = self.held_grasp
            rec.grasp = msgs.GraspCandidate(
                position=g.position.tolist(),
                yaw=float(g.yaw),
                width=float(g.width),
                score=float(g.score),
            )
            return g
        if held:
            state = self.states.latest()
            if state is None:
                raise StageFailure("execution_failure", "no robot state while holding a tool")
            rec.grasp = msgs.GraspCandidate(
                position=state.ee_position,
                yaw=float(yaw_from_quaternion(np.array(state.ee_quaternion))),
                width=state.gripper_width,
                score=1.0,
            )
            return Grasp(np.array(state.ee_position), rec.grasp.yaw, state.gripper_width)
        if affordance.grasp is None:
            raise StageFailure("reasoning_failure", "the reply gives no grasp keypoint")
        mask = next((m for m in marks.masks if m.name == subtask.object_grasped), None)
        if mask is None:
            raise StageFailure("execution_failure", f"no mask of {subtask.object_grasped!r}")
        self.stage(0, rec.attempt, f"grasping {subtask.object_grasped}")
        reply = await self.call(
            "grasping",
            "propose",
            msgs.GraspRequest(
                depth=marks.frame.depth,
                intrinsics=marks.frame.intrinsics,
                extrinsics=marks.frame.extrinsics,
                box=mask.box,
                mask=mask.mask,
                keypoint=affordance.grasp.tolist(),
                max_distance=self.cfg.grasp_max_distance,
                seed=rec.attempt,
            ),
            msgs.GraspReply,
            timeout=self.cfg.grasp_timeout_s,
        )
        if reply.selected < 0:
            raise StageFailure(
                "execution_failure",
                "no grasp near the grasp keypoint: "
                + (reply.selection_error or f"{len(reply.grasps)} grasps"),
            )
        chosen = reply.grasps[reply.selected]
        rec.grasp = chosen
        return Grasp(np.array(chosen.position), chosen.yaw, chosen.width, chosen.score)

    def _path(
        self, affordance: Any, grasp: Any, held: bool, frame: Any, safe_height: Any
    ) -> list[Any]:
        from moka_rt.motion.errors import MotionError
        from moka_rt.motion.path import Phase, plan_path

        try:
            safe_z = safe_height(
                frame.depth, frame.intrinsics, frame.extrinsics, margin=self.cfg.safe_margin
            )
            if held and self.last_safe_z:
                # The arm and the held tool are in this frame: its highest surface is the arm.
                safe_z = self.last_safe_z
            self.last_safe_z = safe_z
            state = self.states.latest()
            start_yaw = 0.0
            if state is not None:
                from moka_rt.motion.pose import yaw_from_quaternion

                start_yaw = float(yaw_from_quaternion(np.array(state.ee_quaternion)))
            path = plan_path(affordance, grasp, safe_z=safe_z, start_yaw=start_yaw)
        except MotionError as exc:
            raise StageFailure("execution_failure", f"path planning: {exc}") from exc
        if held:
            path = [p for p in path if p.phase not in (Phase.PRE_GRASP, Phase.DESCEND, Phase.CLOSE)]
        return path

    # -- video and files -----------------------------------------------------------------------

    def _start_video(self) -> None:
        if self.cfg.video_hz > 0:
            self._video_task = asyncio.create_task(self._capture_video())

    async def _capture_video(self) -> None:
        period = 1.0 / self.cfg.video_hz
        while True:
            try:
                frame = await self.call(
                    "sim", "capture", msgs.CaptureRequest(publish=False), msgs.CameraFrame
                )
                self.video_frames.append(frame.rgb.to_numpy())
            except CallError as exc:
                self.ctx.log.debug("video frame skipped: %s", exc)
            await self.ctx.clock.sleep(period)

    async def _stop_video(self) -> None:
        if self._video_task is not None:
            self._video_task.cancel()
            await asyncio.gather(self._video_task, return_exceptions=True)
            self._video_task = None

    async def _write(self, record: EpisodeRecord, folder: Path) -> None:
        save_episode(folder, record)
        if self.video_frames and not record.video and record.duration_s:
            from moka_rt.episode.video import key_frame_strip, write_video
            from moka_rt.perception import encode_png

            record.video = await self.ctx.run_blocking(
                write_video, folder / "top.mp4", self.video_frames, self.cfg.video_hz
            )
            strip = await self.ctx.run_blocking(key_frame_strip, self.video_frames)
            write_atomic(folder / "video_strip.png", encode_png(strip))
            save_episode(folder, record)
        if self.cfg.report and record.duration_s:
            from moka_rt.episode.report import write_report

            await self.ctx.run_blocking(write_report, folder, record)
