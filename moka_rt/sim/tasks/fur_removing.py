"""``fur_removing``: grasp a lint roller by its handle, then sweep fur off a sweater with it."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions, predicates
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask
from moka_rt.sim.tasks.distractors import vary_colour
from moka_rt.sim.tasks.objects import (
    BOX,
    CYLINDER,
    add_geom,
    add_object,
    add_part,
    axis_quat,
)
from moka_rt.sim.tasks.placing import direction_word
from moka_rt.sim.tasks.scene_task import SceneTask
from moka_rt.sim.tasks.tool_use import held_tool_solution, tool_solution

ROLLER_RADIUS = 0.022
ROLLER_HALF_LENGTH = 0.05
HANDLE_HALF = (0.06, 0.011, 0.011)
"""Handle half extents (m), along the roller's x, behind the roller (-x)."""
ROLLER_SITE_HEIGHT = 0.003
"""The roller's function point sits this far (m) above its lowest line."""
SWEATER_HALF = (0.1, 0.09, 0.003)
"""Sweater patch half extents (m)."""
FUR_HALF_LENGTH = 0.01
FUR_HALF_WIDTH = 0.005
FUR_HALF_HEIGHT = 0.0035
"""Fur tuft half extents (m)."""
LIFTED = 0.03
"""The remover counts as lifted in hand this far (m) above the table (and touching the robot)."""
SWEEP_RUN_UP = 0.05
"""The roller starts at least this far (m) before the nearest fur piece."""
SWEEP_START_OUTSIDE = 0.01
"""The roller also starts at least this far (m) outside the sweater's near edge: the sweep
crosses the whole patch, edge to edge, as one sweeps a sweater. Starting on the patch, 7-8 cm
before the fur, put the sweep's start and end in one top-camera tile in 4 seeds of 10, and a
reply with both waypoints in one tile has no sweep at all."""
SWEEP_PAST_EDGE = 0.06
"""The roller ends this far (m) beyond the sweater's edge."""


class FurRemoving(SceneTask):
    name = "fur_removing"
    instruction = "Grasp the fur remover, then sweep the fur off the sweater with it."
    subtasks = (
        Subtask(
            instruction="Grasp the fur remover by its handle.",
            object_grasped="lint_roller",
            object_unattached="",
            motion_direction="grasp the handle and lift the fur remover up",
        ),
        Subtask(
            instruction="Sweep the fur off the sweater with the fur remover.",
            object_grasped="lint_roller",
            object_unattached="fur",
            motion_direction="roll the roller across the sweater through the fur, pushing "
            "the fur off the sweater's edge",
        ),
    )
    aliases = {  # noqa: RUF012
        "lint_roller": ("fur remover", "lint roller", "roller", "lint brush"),
        "sweater": ("jumper", "pullover", "cloth", "fabric"),
        "fur": ("hair", "pet hair", "lint"),
    }
    distractor_slots = ((-0.15, 0.2), (0.17, -0.22), (-0.17, 0.03))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        roller_xy = self.layout.xy(
            -0.08 + rng.uniform(-0.02, 0.02), -0.14 + rng.uniform(-0.02, 0.02)
        )
        self._build_roller(spec, roller_xy, float(np.pi + rng.uniform(-0.3, 0.3)), top, rng)
        sweater_xy = self.layout.xy(
            0.08 + rng.uniform(-0.02, 0.02), 0.06 + rng.uniform(-0.02, 0.02)
        )
        sweater_yaw = float(rng.uniform(-0.15, 0.15))
        sweater = add_object(spec, "sweater", (*sweater_xy, top), sweater_yaw, free=False)
        add_geom(
            sweater,
            "sweater/knit",
            BOX,
            SWEATER_HALF,
            (0, 0, SWEATER_HALF[2]),
            vary_colour(rng, (0.3, 0.35, 0.6, 1.0), 0.1),
            friction=(0.6, 0.005, 0.0001),
        )
        sweater.add_site(
            name="sweater/patch",
            type=BOX,
            pos=[0, 0, SWEATER_HALF[2]],
            size=list(SWEATER_HALF),
            group=4,
        )
        fur = []
        count = int(rng.integers(3, 5))
        for i in range(count):
            local = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03)])
            c, s = np.cos(sweater_yaw), np.sin(sweater_yaw)
            xy = sweater_xy + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
            name = f"fur_{i}"
            body = add_object(
                spec, name, (*xy, top + 2 * SWEATER_HALF[2]), float(rng.uniform(-np.pi, np.pi))
            )
            # Flat tufts (boxes): round pieces would roll off the sweater on their own.
            add_geom(
                body,
                f"{name}/tuft",
                BOX,
                (FUR_HALF_LENGTH, FUR_HALF_WIDTH, FUR_HALF_HEIGHT),
                (0, 0, FUR_HALF_HEIGHT),
                vary_colour(rng, (0.85, 0.8, 0.7, 1.0)),
                mass=0.001,
                friction=(0.5, 0.005, 0.0001),
            )
            fur.append(name)
        self.object_groups = {"fur": tuple(fur)}
        return ("lint_roller", "sweater", *fur)

    def _build_roller(
        self,
        spec: mujoco.MjSpec,
        xy: np.ndarray,
        yaw: float,
        top: float,
        rng: np.random.Generator,
    ) -> None:
        body = add_object(spec, "lint_roller", (*xy, top), yaw)
        add_geom(
            body,
            "lint_roller/roll",
            CYLINDER,
            (ROLLER_RADIUS, ROLLER_HALF_LENGTH),
            (0, 0, ROLLER_RADIUS),
            (0.95, 0.95, 0.92, 1.0),
            mass=0.04,
            quat=axis_quat((1, 0, 0), np.pi / 2),
            friction=(0.8, 0.01, 0.0001),
        )
        hx, _, hz = HANDLE_HALF
        handle_x = -(ROLLER_RADIUS + 0.004 + hx)
        add_geom(
            body,
            "lint_roller/handle",
            BOX,
            HANDLE_HALF,
            (handle_x, 0, ROLLER_RADIUS),
            vary_colour(rng, (0.8, 0.2, 0.3, 1.0)),
            mass=0.03,
            grip=True,
        )
        add_geom(
            body,
            "lint_roller/neck",
            BOX,
            (0.006, 0.008, 0.008),
            (-ROLLER_RADIUS + 0.002, 0, ROLLER_RADIUS),
            (0.3, 0.3, 0.3, 1.0),
            mass=0.005,
        )
        foot_half = (ROLLER_RADIUS - hz) / 2
        add_geom(
            body,
            "lint_roller/foot",
            BOX,
            (0.008, 0.008, foot_half),
            (handle_x - hx + 0.008, 0, foot_half),
            (0.3, 0.3, 0.3, 1.0),
            mass=0.005,
        )
        add_part(body, "lint_roller/handle", (handle_x - 0.01, 0, ROLLER_RADIUS))
        add_part(body, "lint_roller/roller", (0, 0, ROLLER_SITE_HEIGHT))

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        if index == 0:
            return self.held(model, data, "lint_roller", LIFTED)
        fur = self.object_groups["fur"]
        off = sum(
            not predicates.in_site_footprint(
                model, data, "sweater/patch", predicates.body_pos(data, n)
            )
            for n in fur
        )
        return bool(off > len(fur) / 2)

    def _sweep(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pre-contact, target and post-contact of the roller's function point: toward -y,
        through the fur still on the sweater (all of it when none is: a retry rolls over what
        an earlier pass left)."""
        pieces = [predicates.body_pos(data, n) for n in self.object_groups["fur"]]
        left = [p for p in pieces if predicates.in_site_footprint(model, data, "sweater/patch", p)]
        fur = np.array(left or pieces)
        sweater = predicates.site_pos(data, "sweater/patch")
        direction = -predicates.body_axis(data, "sweater", 1)
        along = (fur - sweater) @ direction
        z = sweater[2] + SWEATER_HALF[2] + ROLLER_SITE_HEIGHT + 0.001
        centre = np.array([*np.mean(fur, 0)[:2], z])
        side = centre - direction * ((centre - sweater) @ direction)
        start = min(along.min() - SWEEP_RUN_UP, -(SWEATER_HALF[1] + SWEEP_START_OUTSIDE))
        pre = side + direction * start
        target = side + direction * along.mean()
        post = side + direction * (SWEATER_HALF[1] + SWEEP_PAST_EDGE)
        for p in (pre, target, post):
            p[2] = z
        return pre, target, post

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        handle = predicates.site_pos(data, "lint_roller/handle")
        yaw = motions.yaw_closing_along(predicates.body_yaw(data, "lint_roller") + np.pi / 2)
        parts = {"grasp": "lint_roller/handle"}
        if index == 0:
            return GroundTruthAffordance(
                grasp=handle,
                function=handle,
                target=motions.lifted(handle, 0.1),
                pre_contact=handle,
                post_contact=motions.lifted(handle, 0.1),
                target_angle="upward",
                grasp_yaw=yaw,
                release=False,
                parts=parts,
            )
        pre, target, post = self._sweep(model, data)
        return GroundTruthAffordance(
            grasp=handle,
            function=predicates.site_pos(data, "lint_roller/roller"),
            target=target,
            pre_contact=pre,
            post_contact=post,
            target_angle=direction_word(post - pre),
            grasp_yaw=yaw,
            release=False,
            parts={**parts, "function": "lint_roller/roller", "target": "fur"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        assert gt.grasp is not None and gt.grasp_yaw is not None
        if index == 0:
            grasp = motions.grasp_height(gt.grasp, self.table.top_z)
            return motions.pick(grasp, gt.grasp_yaw, lift=0.1)
        assert gt.function is not None
        held = predicates.height_above(data, "lint_roller", self.table) > LIFTED
        direction = gt.post_contact - gt.pre_contact
        # Roller leading, handle trailing: the roller's +x points along the sweep.
        heading = float(np.arctan2(direction[1], direction[0]))
        path = [gt.pre_contact, gt.target, gt.post_contact]
        if held:
            return held_tool_solution(
                data, "lint_roller", "lint_roller/roller", heading, path, release=False
            )
        return tool_solution(
            gt.grasp,
            gt.function,
            predicates.body_yaw(data, "lint_roller"),
            gt.grasp_yaw,
            heading,
            [gt.pre_contact, gt.target, gt.post_contact],
            held=held,
            release=False,
            table_top=self.table.top_z,
        )
