"""``table_wiping``: glasses into their case, then sweep the trash into a zone with a broom."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions, placing, predicates
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask
from moka_rt.sim.tasks.distractors import vary_colour
from moka_rt.sim.tasks.objects import (
    BOX,
    CYLINDER,
    add_geom,
    add_object,
    add_open_box,
    add_part,
    add_zone,
)
from moka_rt.sim.tasks.scene_task import SceneTask
from moka_rt.sim.tasks.tool_use import tool_solution

CASE_INNER = (0.17, 0.10)
"""Glasses case inner length and width (m): wide enough for the closed fingers around the frame."""
CASE_DEPTH = 0.025
TRASH_SIZE = 0.009
"""Half size (m) of a trash cube."""
SWEEP_RUN_UP = 0.08
"""The broom head starts this far (m) behind the trash, opposite the zone."""
POST_SHORT = 0.02
"""The head stops this far (m) before the zone centre."""
ZONE_HALF = (0.09, 0.055, 0.06)
"""Half extents (m) of the trash zone at the table edge (x, y, height)."""
HEAD_HALF = (0.07, 0.02, 0.02)
"""Broom head half extents (m): 14 cm wide."""
HANDLE_LENGTH = 0.24
HANDLE_HALF = 0.01
"""Half thickness (m) of the square broom handle: a 2 cm handle."""
HEAD_SITE_HEIGHT = 0.008
"""The broom's function point sits this far (m) above the head's bottom, on its front face."""


def add_glasses(spec: mujoco.MjSpec, xy: np.ndarray, yaw: float, top_z: float) -> None:
    """Folded glasses: the frame's top bar (grasped), two lenses and the folded temples."""
    body = add_object(spec, "glasses", (*xy, top_z), yaw)
    frame = (0.12, 0.12, 0.14, 1.0)
    add_geom(
        body,
        "glasses/frame",
        BOX,
        (0.068, 0.004, 0.009),
        (0, 0.02, 0.009),
        frame,
        mass=0.012,
        grip=True,
    )
    # The lenses stay clear of the middle, where the fingers close on the frame and temples.
    for side, x in (("l", 0.033), ("r", -0.033)):
        add_geom(
            body,
            f"glasses/lens_{side}",
            CYLINDER,
            (0.0175, 0.004),
            (x, 0, 0.004),
            (0.55, 0.7, 0.85, 1.0),
            mass=0.005,
        )
    add_geom(
        body,
        "glasses/temples",
        BOX,
        (0.062, 0.004, 0.005),
        (0, -0.022, 0.005),
        frame,
        mass=0.008,
        grip=True,
    )
    add_part(body, "glasses/frame", (0, -0.001, 0.009))
    add_part(body, "glasses/bottom", (0, 0, 0))


def add_broom(spec: mujoco.MjSpec, xy: np.ndarray, yaw: float, top_z: float, rgba: list) -> None:
    """A broom lying flat: head at the origin (front face -y), a square handle along +y."""
    body = add_object(spec, "broom", (*xy, top_z), yaw)
    hx, hy, hz = HEAD_HALF
    add_geom(body, "broom/head", BOX, (hx, hy, hz * 0.5), (0, 0, hz * 1.5), rgba, mass=0.06)
    add_geom(
        body,
        "broom/bristles",
        BOX,
        (hx - 0.003, hy - 0.002, hz * 0.5),
        (0, 0, hz * 0.5),
        (0.3, 0.25, 0.2, 1.0),
        mass=0.03,
        friction=(0.3, 0.005, 0.0001),
    )
    z = 2 * hz - HANDLE_HALF
    add_geom(
        body,
        "broom/handle",
        BOX,
        (HANDLE_HALF, HANDLE_LENGTH / 2, HANDLE_HALF),
        (0, hy + HANDLE_LENGTH / 2, z),
        (0.5, 0.35, 0.2, 1.0),
        mass=0.05,
        grip=True,
    )
    cap_half = (z + HANDLE_HALF) / 2
    add_geom(
        body,
        "broom/end_cap",
        BOX,
        (0.012, 0.012, cap_half),
        (0, hy + HANDLE_LENGTH, cap_half),
        rgba,
        mass=0.01,
    )
    add_part(body, "broom/handle", (0, hy + HANDLE_LENGTH * 0.55, z))
    add_part(body, "broom/head", (0, -hy, HEAD_SITE_HEIGHT))


class TableWiping(SceneTask):
    name = "table_wiping"
    instruction = (
        "Move the glasses into the glasses case, then sweep the trash off the table with the broom."
    )
    subtasks = (
        Subtask(
            instruction="Put the glasses into the glasses case.",
            object_grasped="glasses",
            object_unattached="glasses_case",
            motion_direction="lift the glasses and lower them into the open case",
        ),
        Subtask(
            instruction="Sweep the trash off the table with the broom.",
            object_grasped="broom",
            object_unattached="trash",
            motion_direction="push the broom head across the table, sweeping the trash "
            "toward the trash zone at the table edge",
        ),
    )
    aliases = {  # noqa: RUF012
        "glasses": ("eyeglasses", "spectacles", "sunglasses"),
        "glasses_case": ("glasses case", "case", "eyeglass case"),
        "broom": ("brush", "sweeper"),
        "trash": ("rubbish", "garbage", "paper scraps", "debris"),
        "trash_zone": ("trash area", "table edge", "edge zone"),
    }
    distractor_slots = ((-0.16, 0.03), (0.17, 0.3), (-0.17, -0.28))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        add_glasses(
            spec,
            self.layout.xy(-0.12 + rng.uniform(-0.02, 0.02), -0.1 + rng.uniform(-0.03, 0.03)),
            float(rng.uniform(-0.3, 0.3)),
            top,
        )
        case_yaw = float(rng.uniform(-0.15, 0.15))
        case = add_object(
            spec,
            "glasses_case",
            (
                *self.layout.xy(-0.11 + rng.uniform(-0.02, 0.02), 0.14 + rng.uniform(-0.02, 0.02)),
                top,
            ),
            case_yaw,
        )
        add_open_box(
            case,
            "glasses_case",
            CASE_INNER,
            CASE_DEPTH,
            vary_colour(rng, (0.55, 0.2, 0.15, 1.0)),
            mass=0.25,
        )
        broom_xy = self.layout.xy(0.1 + rng.uniform(-0.02, 0.02), -0.03 + rng.uniform(-0.02, 0.02))
        add_broom(
            spec,
            broom_xy,
            float(rng.uniform(-0.2, 0.2)),
            top,
            vary_colour(rng, (0.2, 0.5, 0.75, 1.0)),
        )
        count = int(rng.integers(2, 4))
        trash = []
        for i in range(count):
            u = 0.1 + (i - (count - 1) / 2) * 0.045 + rng.uniform(-0.01, 0.01)
            v = -0.14 + rng.uniform(-0.015, 0.015)
            name = f"trash_{i}"
            body = add_object(spec, name, (*self.layout.xy(u, v), top), float(rng.uniform(-1, 1)))
            add_geom(
                body,
                f"{name}/scrap",
                BOX,
                (TRASH_SIZE,) * 3,
                (0, 0, TRASH_SIZE),
                vary_colour(rng, (0.9, 0.9, 0.85, 1.0), 0.1),
                mass=0.005,
                friction=(0.5, 0.005, 0.0001),
            )
            trash.append(name)
        self.object_groups = {"trash": tuple(trash)}
        add_zone(
            spec, "trash_zone", (*self.layout.xy(0.1, -0.27), top), ZONE_HALF, (0.9, 0.3, 0.3, 0.6)
        )
        return ("glasses", "glasses_case", "broom", *trash, "trash_zone")

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        if index == 0:
            glasses = predicates.body_pos(data, "glasses")
            rim = predicates.body_pos(data, "glasses_case")[2] + CASE_DEPTH
            return bool(
                predicates.in_site_footprint(model, data, "glasses_case/footprint", glasses)
                and glasses[2] < rim
                and predicates.is_resting(data, "glasses")
            )
        trash = self.object_groups["trash"]
        inside = sum(
            predicates.in_site_footprint(model, data, "trash_zone", predicates.body_pos(data, n))
            for n in trash
        )
        return bool(inside > len(trash) / 2)

    def _sweep(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Centroid of the trash still outside the zone (all of it when none is) and the unit
        horizontal direction from it to the zone: a retry aims at what an earlier sweep left."""
        pieces = [predicates.body_pos(data, n) for n in self.object_groups["trash"]]
        left = [p for p in pieces if not predicates.in_site_footprint(model, data, "trash_zone", p)]
        trash = np.mean(left or pieces, 0)
        direction = predicates.site_pos(data, "trash_zone") - trash
        direction[2] = 0.0
        return trash, direction / np.linalg.norm(direction)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        if index == 0:
            yaw = predicates.body_yaw(data, "glasses")
            return placing.place_affordance(
                predicates.site_pos(data, "glasses/frame"),
                motions.yaw_closing_along(yaw + np.pi / 2),
                predicates.site_pos(data, "glasses/bottom"),
                predicates.site_pos(data, "glasses_case/inside"),
                {
                    "grasp": "glasses/frame",
                    "function": "glasses/bottom",
                    "target": "glasses_case/inside",
                },
            )
        trash, direction = self._sweep(model, data)
        target = trash.copy()
        target[2] = self.table.top_z + HEAD_SITE_HEIGHT + 0.002
        zone = predicates.site_pos(data, "trash_zone")
        # Stop short of the zone centre: the pieces ride a little ahead of the head.
        post = np.array([zone[0], zone[1], target[2]]) - POST_SHORT * direction
        return GroundTruthAffordance(
            grasp=predicates.site_pos(data, "broom/handle"),
            function=predicates.site_pos(data, "broom/head"),
            target=target,
            pre_contact=target - SWEEP_RUN_UP * direction,
            post_contact=post,
            target_angle=placing.direction_word(direction),
            grasp_yaw=motions.yaw_closing_along(predicates.body_yaw(data, "broom")),
            release=True,
            parts={"grasp": "broom/handle", "function": "broom/head", "target": "trash"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        if index == 0:
            turn = motions.wrap_half_turn(
                predicates.body_yaw(data, "glasses_case") - predicates.body_yaw(data, "glasses")
            )
            return placing.place_solution(gt, self.table.top_z, turn=turn)
        _, direction = self._sweep(model, data)
        # The head's front face (broom -y) must lead: broom +y points against the sweep.
        heading = float(np.arctan2(-direction[1], -direction[0])) - np.pi / 2
        assert gt.grasp is not None and gt.function is not None and gt.grasp_yaw is not None
        return tool_solution(
            gt.grasp,
            gt.function,
            predicates.body_yaw(data, "broom"),
            gt.grasp_yaw,
            heading,
            [gt.pre_contact, gt.target, gt.post_contact],
            held=False,
            release=True,
            table_top=self.table.top_z,
        )
