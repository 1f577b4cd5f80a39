"""The ``grasping`` actor: ``grasping/propose`` samples antipodal top-down grasps on a depth
image (in a worker thread) and picks the best one near the lifted grasp keypoint."""

from __future__ import annotations

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.runtime import Actor


class GraspingConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    num_grasps: int = 30
    friction_coef: float = 0.5
    """Coulomb friction of the friction cone."""
    max_width: float = 0.08
    """The gripper's full opening (m)."""
    depth_offset: float = 0.02
    """How far below the top surface the fingertips close (m)."""
    prefer_within: float = 0.015
    """Of the grasps this much (m) farther from the keypoint than the nearest, the best scored
    is taken (a squarely closing grasp does not twist the object)."""


class GraspingActor(Actor[GraspingConfig]):
    Config = GraspingConfig

    async def setup(self) -> None:
        from moka_rt.grasping.antipodal import AntipodalGraspSampler
        from moka_rt.grasping.config import AntipodalConfig

        cfg = self.config
        self.sampler = AntipodalGraspSampler(
            AntipodalConfig(
                num_grasps=cfg.num_grasps,
                friction_coef=cfg.friction_coef,
                max_width=cfg.max_width,
                depth_offset=cfg.depth_offset,
            )
        )
        self.ctx.serve("propose", self.propose, msgs.GraspRequest)

    async def propose(self, req: msgs.GraspRequest) -> msgs.GraspReply:
        return await self.ctx.run_blocking(self._propose, req)

    def _propose(self, req: msgs.GraspRequest) -> msgs.GraspReply:
        from moka_rt.grasping.errors import GraspSelectionError
        from moka_rt.grasping.grasp import select_grasp

        mask = req.mask.to_numpy().astype(bool) if req.mask is not None else None
        grasps = self.sampler.sample(
            req.depth.to_numpy(),
            np.asarray(req.intrinsics),
            np.asarray(req.extrinsics),
            tuple(req.box),
            rng=req.seed,
            mask=mask,
        )
        reply = msgs.GraspReply(
            grasps=[
                msgs.GraspCandidate(
                    position=g.position.tolist(),
                    yaw=float(g.yaw),
                    width=float(g.width),
                    score=float(g.score),
                )
                for g in grasps
            ]
        )
        if req.keypoint:
            try:
                chosen = select_grasp(
                    grasps, np.asarray(req.keypoint), req.max_distance, self.config.prefer_within
                )
                reply.selected = grasps.index(chosen)
            except GraspSelectionError as exc:
                reply.selection_error = str(exc)
        return reply
