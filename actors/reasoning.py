"""The ``reasoning`` actor: the VLM queries of MOKA as cancellable goals.

``reasoning/plan`` (high-level: instruction + image -> subtasks), ``reasoning/motion``
(low-level: subtask + annotated image -> keypoints, waypoints, angle) and ``reasoning/single``
(the no-hierarchy ablation: both in one query on an image of every object's marks). Each reply
is parsed and validated against what was drawn; a bad reply is re-asked with the error stated,
a bounded number of times, then answered as a reasoning failure. The HTTP wait is async, so the
event loop stays free while the VLM thinks. With the ``oracle`` backend the simulator's ground
truth answers (``sim/task``, ``sim/ground_truth``).
"""

from __future__ import annotations

from typing import Any, Literal

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.reasoning.vlm.config import VLMConfig
from moka_rt.runtime import Actor, GoalContext


class ReasoningConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    vlm: VLMConfig = msgspec.field(default_factory=VLMConfig)
    reasks: int = 2
    """Re-asks after an invalid reply, each stating what was wrong."""
    point_descriptions: bool = True
    """Ablation switch: ``false`` leaves the keypoint and waypoint definitions out."""
    chain_of_thought: bool = True
    """Ablation switch: ``false`` asks for the JSON without step-by-step reasoning."""
    mode: Literal["zero-shot", "in-context"] = "zero-shot"
    examples_dir: str = "runs/examples"
    """In-context mode: the store of successful (image, subtask, reply) examples."""
    num_examples: int = 2
    sim_actor: str = "sim"
    call_timeout_s: float = 15.0


class ReasoningActor(Actor[ReasoningConfig]):
    Config = ReasoningConfig

    async def setup(self) -> None:
        from moka_rt.reasoning.vlm.factory import make_backend

        self.backend = make_backend(self.config.vlm)
        self.ctx.serve_goal("plan", self.plan, msgs.PlanRequest)
        self.ctx.serve_goal("motion", self.motion, msgs.MotionQuery)
        self.ctx.serve_goal("check", self.check, msgs.CheckQuery)
        self.ctx.serve_goal("single", self.single, msgs.SingleQuery)
        self.ctx.event(
            "vlm",
            f"VLM backend {self.config.vlm.backend}"
            + (f" ({self.config.vlm.model})" if self.config.vlm.model else ""),
        )

    async def _ask(self, request, parse) -> tuple[Any, dict[str, Any]]:
        """Ask, re-asking after an invalid reply; the parsed value (None when no reply
        validated or the VLM failed) and the answer's common fields (text, attempts, backend,
        model, latency_s, error)."""
        from moka_rt.reasoning.errors import ReplyError
        from moka_rt.reasoning.prompting import reask_request
        from moka_rt.reasoning.vlm.base import VLMError

        cfg = self.config
        unanswered = dict(
            text="", attempts=0, backend=cfg.vlm.backend, model=cfg.vlm.model, latency_s=0.0
        )
        fields = dict(unanswered)
        latency, error = 0.0, ""
        for attempts in range(1, cfg.reasks + 2):
            try:
                answer = await self.backend.complete(request)
            except VLMError as exc:
                return None, {**unanswered, "error": f"VLM: {exc}"}
            latency += answer.latency_s
            fields.update(
                text=answer.text,
                attempts=attempts,
                backend=answer.backend,
                model=answer.model,
                latency_s=latency,
            )
            try:
                return parse(answer.text), {**fields, "error": ""}
            except ReplyError as exc:
                error = str(exc)
                self.ctx.event("reask", f"reply {attempts} invalid: {error}", level="warning")
                request = reask_request(request, answer.text, exc)
        return None, {**fields, "error": error}

    async def plan(self, req: msgs.PlanRequest, goal: GoalContext) -> msgs.PlanAnswer:
        from moka_rt.reasoning.oracle import OracleContext
        from moka_rt.reasoning.prompting import plan_request
        from moka_rt.reasoning.replies import parse_plan

        self.backend.new_episode()
        request = plan_request(req.instruction, req.image_png)
        if self.config.vlm.backend == "oracle":
            info = await self.ctx.call(
                self.config.sim_actor,
                "task",
                msgs.Empty(),
                msgs.TaskInfo,
                timeout=self.config.call_timeout_s,
            )
            request = request.with_context(OracleContext.for_plan(_task_subtasks(info)))
        subtasks, fields = await self._ask(request, parse_plan)
        return msgs.PlanAnswer(
            subtasks=subtasks or [],
            **fields,
        )

    async def motion(self, req: msgs.MotionQuery, goal: GoalContext) -> msgs.MotionAnswer:
        from moka_rt.reasoning.oracle import OracleContext, PinholeCamera
        from moka_rt.reasoning.prompting import motion_request
        from moka_rt.reasoning.replies import parse_motion

        cfg = self.config
        examples = self._examples(req) if cfg.mode == "in-context" else []
        request = motion_request(
            req.subtask,
            req.annotated_png,
            req.markset,
            point_descriptions=cfg.point_descriptions,
            chain_of_thought=cfg.chain_of_thought,
            examples=examples,
        )
        if cfg.vlm.backend == "oracle":
            from moka_rt.sim.wire import ground_truth_affordance

            gt = req.ground_truth or await self.ctx.call(
                cfg.sim_actor,
                "ground_truth",
                msgs.SubtaskIndex(index=req.subtask_index),
                msgs.GroundTruth,
                timeout=cfg.call_timeout_s,
            )
            camera = PinholeCamera(
                np.asarray(req.intrinsics, float), np.asarray(req.extrinsics, float)
            )
            request = request.with_context(
                OracleContext.for_motion(
                    req.subtask, ground_truth_affordance(gt), req.markset, camera, req.table_z
                ),
            )

        def parse(text: str) -> msgs.MotionReply:
            return parse_motion(text, req.markset, req.subtask)

        reply, fields = await self._ask(request, parse)
        return msgs.MotionAnswer(
            reply=reply,
            **fields,
        )

    async def single(self, req: msgs.SingleQuery, goal: GoalContext) -> msgs.SingleAnswer:
        from moka_rt.reasoning.prompting import single_query_request
        from moka_rt.reasoning.replies import parse_single

        cfg = self.config
        self.backend.new_episode()
        request = single_query_request(
            req.instruction,
            req.annotated_png,
            req.markset,
            point_descriptions=cfg.point_descriptions,
            chain_of_thought=cfg.chain_of_thought,
        )
        if cfg.vlm.backend == "oracle":
            request = request.with_context(await self._single_context(req))

        def parse(text: str) -> list[msgs.SingleStep]:
            return [
                msgs.SingleStep(subtask=subtask, reply=reply)
                for subtask, reply in parse_single(text, req.markset)
            ]

        steps, fields = await self._ask(request, parse)
        return msgs.SingleAnswer(
            steps=steps or [],
            **fields,
        )

    async def _single_context(self, req: msgs.SingleQuery):
        """The oracle's context of a single query: the task's subtasks and ground truths."""
        from moka_rt.reasoning.oracle import OracleContext, PinholeCamera
        from moka_rt.sim.wire import ground_truth_affordance

        cfg = self.config
        info = await self.ctx.call(
            cfg.sim_actor, "task", msgs.Empty(), msgs.TaskInfo, timeout=cfg.call_timeout_s
        )
        truths = list(req.ground_truths)
        for index in range(len(truths), len(info.subtasks)):
            truths.append(
                await self.ctx.call(
                    cfg.sim_actor,
                    "ground_truth",
                    msgs.SubtaskIndex(index=index),
                    msgs.GroundTruth,
                    timeout=cfg.call_timeout_s,
                )
            )
        return OracleContext.for_single(
            _task_subtasks(info),
            [ground_truth_affordance(gt) for gt in truths[: len(info.subtasks)]],
            req.markset,
            PinholeCamera(np.asarray(req.intrinsics, float), np.asarray(req.extrinsics, float)),
            req.table_z,
        )

    async def check(self, req: msgs.CheckQuery, goal: GoalContext) -> msgs.CheckAnswer:
        from moka_rt.reasoning.oracle import OracleContext
        from moka_rt.reasoning.prompting import check_request
        from moka_rt.reasoning.replies import parse_check

        cfg = self.config
        request = check_request(req.instruction, req.before_png, req.after_png)
        if cfg.vlm.backend == "oracle":
            truth = await self.ctx.call(
                cfg.sim_actor,
                "check",
                msgs.SubtaskIndex(index=req.subtask_index),
                msgs.CheckReply,
                timeout=cfg.call_timeout_s,
            )
            request = request.with_context(OracleContext.for_check(truth.success))
        verdict, fields = await self._ask(request, parse_check)
        return msgs.CheckAnswer(
            success=bool(verdict and verdict.success),
            reason=verdict.reason if verdict else "",
            **fields,
        )

    def _examples(self, req: msgs.MotionQuery) -> list:
        """Successful examples of the same task and subtask, never from the query's own seed."""
        from moka_rt.reasoning.examples import ExampleStore

        store = ExampleStore(self.config.examples_dir)
        return store.select(
            self.config.num_examples,
            exclude_seed=req.seed,
            task=req.task or None,
            subtask_index=req.subtask_index,
        )


def _task_subtasks(info: msgs.TaskInfo) -> list:
    """The sim task's subtasks as the oracle's ground truth."""
    from moka_rt.sim.tasks.base import Subtask

    return [
        Subtask(s.instruction, s.object_grasped, s.object_unattached, s.motion_direction)
        for s in info.subtasks
    ]
