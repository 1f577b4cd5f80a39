"""One attempt at a subtask: marks and the motion query (or the single query's step), lifting
the reply to 3-D, the judge, the grasp, the path, execution and the check, each timed; a
failure becomes the attempt's outcome with its reason."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from actors.episode_requests import StageFailure
from actors.episode_stages import EpisodeStages
from actors.single_query import SingleQueryFailure
from moka_rt import msgs
from moka_rt.episode.record import (
    AttemptRecord,
    write_atomic,
)
from moka_rt.runtime import CallError, GoalError, NoSuchActor


class EpisodeAttempts(EpisodeStages):
    """Runs the attempts of an episode's subtasks."""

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
            lost = isinstance(exc, NoSuchActor) or (
                isinstance(exc, GoalError) and exc.status == "lost"
            )
            if lost:
                await self._wait_back(exc.actor)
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

    async def _wait_back(self, actor: str) -> None:
        """A peer that went away is restarted by its supervisor (``restart = "on-failure"``):
        the next attempt waits for it, up to ``startup_timeout_s``, instead of failing at once
        on its absence."""
        self.ctx.event("peer", f"{actor} went away; waiting for it to come back", level="warning")
        try:
            await self.ctx.wait_for_actors([actor], timeout=self.cfg.startup_timeout_s)
        except TimeoutError as exc:
            self.ctx.log.warning("%s", exc)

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
            align_axes=self.cfg.align_axes,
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

        misjudged = await self._judge(
            index, reply, affordance, marks, rec, truth, subtask.object_unattached
        )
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
