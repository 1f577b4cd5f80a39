"""The ``orchestrator`` actor: runs MOKA episodes over the other actors' requests.

Plan once; for each subtask and attempt: neutral pose (unless a tool is held for it), fresh
marks, the motion query, lifting, in simulation a judgement against the ground truth, a grasp
(unless held), execution, the check. Every request has a timeout; the outcome of each subtask
is ``success``, ``reasoning_failure`` or ``execution_failure``; the episode folder gets
``episode.json``, the pictures, a video and ``report.html``. As the job of ``moka-rt run`` it
runs one episode at start; ``orchestrator/episode`` (a goal) runs more, as ``moka-rt eval`` does.

With ``recorder`` set, each episode is recorded (``recorder/begin``, ``subtask``, ``end``). In
``mode = "policy"`` a distilled student acts instead of the MOKA loop
(:mod:`actors.policy_episode`): the same records come out, so the evaluation tables work
unchanged.
"""

from __future__ import annotations

import asyncio
from typing import Literal

import msgspec

from moka_rt import msgs
from moka_rt.runtime import Actor, GoalContext, JobResult


class OrchestratorConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    mode: Literal["moka", "policy"] = "moka"
    """``moka``: the MOKA loop over perception, reasoning, grasping and the controller;
    ``policy``: the ``policy`` actor acts on each subtask until the sim's check succeeds."""
    run_on_start: bool = True
    """Run one episode at start (the job of ``moka-rt run``); else wait for requests."""
    task: str = ""
    """Reset the sim to this task first ("" = the sim's own)."""
    seed: int = -1
    instruction: str = ""
    """Overrides the task's instruction."""
    attempts: int = 3
    """Tries per subtask, each with fresh perception."""
    output_dir: str = "runs"
    examples_dir: str = ""
    """Save each successful subtask's (annotated image, subtask, reply) here for in-context
    mode ("" = do not save)."""
    check: Literal["sim", "vlm"] = "sim"
    hierarchy: bool = True
    """Ablation switch: ``false`` asks one query for the plan and every subtask's motion, on
    an image with every object's marks (the paper's "without hierarchy")."""
    objects: list[str] = []
    """Without the hierarchy: the objects to mark ([] = the sim's task objects)."""
    judge: bool = True
    """In simulation, judge each reply against the ground-truth parts before executing."""
    execute_misjudged: bool = True
    """Execute a reply judged wrong anyway (its outcome is a reasoning failure regardless)."""
    above_offset: float = 0.12
    approach_distance: float = 0.08
    follow_distance: float = 0.12
    waypoint_mode: Literal["nearest", "sample", "centre"] = "nearest"
    align_axes: bool = True
    """Putting an elongated object into an elongated container lines their long axes up."""
    grasp_max_distance: float = 0.05
    safe_margin: float = 0.12
    video_hz: float = 2.0
    """Top-camera frames per second of runtime for the episode video (0 = none)."""
    plan_timeout_s: float = 180.0
    motion_timeout_s: float = 180.0
    marks_timeout_s: float = 30.0
    grasp_timeout_s: float = 30.0
    execute_timeout_s: float = 240.0
    call_timeout_s: float = 15.0
    startup_timeout_s: float = 60.0
    report: bool = True
    recorder: str = ""
    """Record each episode with this actor (``recorder``; "" = do not record). A recorder
    failure is logged and never fails the episode."""
    recorder_timeout_s: float = 30.0
    policy_time_limit_s: float = 60.0
    """Policy mode: runtime seconds a subtask may take before it is an execution failure."""
    policy_check_period_s: float = 1.0
    """Policy mode: runtime seconds between the sim's success checks."""


class OrchestratorActor(Actor[OrchestratorConfig]):
    Config = OrchestratorConfig
    PEERS = ("sim", "perception", "reasoning", "grasping", "controller")
    POLICY_PEERS = ("sim", "policy")

    @property
    def peers(self) -> list[str]:
        """The actors this orchestrator's episodes need."""
        peers = self.POLICY_PEERS if self.config.mode == "policy" else self.PEERS
        return list(peers) + ([self.config.recorder] if self.config.recorder else [])

    async def setup(self) -> None:
        self.states = self.ctx.subscribe("robot/state", msgs.RobotState)
        self.ctx.serve_goal("episode", self.episode_goal, msgs.EpisodeRequest)
        self._busy = asyncio.Lock()

    async def run(self) -> JobResult | None:
        if not self.config.run_on_start:
            return await super().run()
        await self.ctx.wait_for_actors(self.peers, timeout=self.config.startup_timeout_s)
        cfg = self.config
        record, folder = await self.episode(
            msgs.EpisodeRequest(task=cfg.task, seed=cfg.seed, instruction=cfg.instruction), None
        )
        return JobResult(
            ok=record.success,
            summary=(
                f"episode {'succeeded' if record.success else 'failed'}: {record.task} seed "
                f"{record.seed} -> {folder}"
            ),
            data={"folder": str(folder)},
        )

    async def episode_goal(self, req: msgs.EpisodeRequest, goal: GoalContext) -> msgs.EpisodeResult:
        record, folder = await self.episode(req, goal)
        return msgs.EpisodeResult(
            success=record.success, folder=str(folder), record_json=msgspec.json.encode(record)
        )

    async def episode(self, req: msgs.EpisodeRequest, goal: GoalContext | None):
        from actors.episode_runner import EpisodeRunner
        from actors.policy_episode import PolicyEpisodeRunner

        runner_type = PolicyEpisodeRunner if self.config.mode == "policy" else EpisodeRunner
        async with self._busy:
            runner = runner_type(self.ctx, self.config, self.states, goal)
            return await runner.run(req)
