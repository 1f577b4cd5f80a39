"""The stages of an attempt that ask one actor each: marks, ground truth, the success check,
the judge, grasp proposal, path planning, putting a tool down, saving an in-context example."""

from __future__ import annotations

from typing import Any

import numpy as np

from actors.episode_requests import EpisodeRequests, StageFailure
from moka_rt import msgs
from moka_rt.episode.record import (
    AttemptRecord,
)
from moka_rt.runtime import CallError, GoalError


class EpisodeStages(EpisodeRequests):
    """One request per stage; a failure raises :class:`StageFailure` with its outcome."""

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
                    # Only the VLM check shows the frame itself (as the "before" image).
                    frame_rgb=self.cfg.check != "sim",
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
        unattached: str | None = None,
    ) -> bool:
        """Judge the reply against the ground truth as of its image (``truth`` when the image
        is older than now); ``unattached`` is the subtask's unattached object."""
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
            unattached=unattached,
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
