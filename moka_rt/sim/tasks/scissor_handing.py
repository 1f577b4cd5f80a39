"""``scissor_handing``: grasp the scissors by the blades, hand them over handles first."""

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
    add_zone,
    yaw_quat,
)
from moka_rt.sim.tasks.placing import direction_word
from moka_rt.sim.tasks.scene_task import SceneTask
from moka_rt.sim.tasks.tool_use import held_tool_solution, tool_solution

BLADE_LENGTH = 0.09
THICKNESS = 0.012
"""Scissors thickness (m): the pads reach a 1.2 cm object lying flat."""
GRASP_X = 0.065
"""Grasp point along the blades (m from the pivot, toward the tips)."""
HANDLE_X = -0.045
"""Handle rings' centre (m from the pivot)."""
LIFTED = 0.03
"""Scissors count as grasped this far (m) above the table, touching the robot."""
BLADE_SIDE = 0.02
"""The robot's contacts must lie this far (m) or more toward the blade tips from the pivot."""
ZONE_HALF = (0.08, 0.07, 0.09)
"""Person's hand zone half extents (m): a box above the table edge."""
ZONE_LIFT = 0.08
"""The zone box starts this high (m) above the table: the scissors must be up in the hand (its
palm is 10 cm up), not on the table below it."""
FINGERS_HALF = (0.035, 0.045, 0.008)
"""Half extents (m) of the person's outstretched fingers: 9 cm long toward the table centre, so
scissors let go with their handles in the hand, up to 4 cm short of the palm, have their pivot
(about their centre of mass, 4.5 cm from the handles) over the fingers and stay in the hand."""
HANDOVER_ALIGN = np.cos(np.deg2rad(35.0))
"""The handle-to-blade axis must point within 35 degrees of away-from-the-person."""
HANDOVER_APPROACH = 0.1
"""The handles are lowered into the hand from this far (m) above it."""


class ScissorHanding(SceneTask):
    name = "scissor_handing"
    instruction = "Grasp the scissors and hand them to the person."
    subtasks = (
        Subtask(
            instruction="Grasp the scissors by the blades.",
            object_grasped="scissors",
            object_unattached="",
            motion_direction="grasp the closed blades near their end and lift the scissors",
        ),
        Subtask(
            instruction="Hand the scissors to the person, handles first.",
            object_grasped="scissors",
            object_unattached="person_hand",
            motion_direction="move the scissors to the person's hand with the handles "
            "pointing toward the person",
        ),
    )
    aliases = {  # noqa: RUF012
        "scissors": ("pair of scissors", "shears"),
        "person_hand": ("person", "hand", "person's hand", "human hand"),
    }
    distractor_slots = ((0.13, -0.16), (-0.16, 0.14), (0.15, 0.05))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        xy = self.layout.xy(-0.08 + rng.uniform(-0.02, 0.02), -0.1 + rng.uniform(-0.03, 0.03))
        self._build_scissors(spec, xy, float(rng.uniform(-0.4, 0.4)), top, rng)
        zone_xy = self.layout.xy(0.05 + rng.uniform(-0.02, 0.02), 0.25)
        zone = add_zone(
            spec,
            "person_hand",
            (*zone_xy, top),
            (ZONE_HALF[0], ZONE_HALF[1], ZONE_HALF[2]),
            (0.95, 0.8, 0.65, 0.5),
        )
        zone.first_site().name = "person_hand_zone"
        zone.first_site().pos = [0, 0, ZONE_LIFT + ZONE_HALF[2]]
        skin = vary_colour(rng, (0.9, 0.72, 0.6, 1.0))
        palm_z = ZONE_LIFT + 0.02
        # An open hand held still, palm up, reaching in over the far (+y) edge. The palm and
        # the outstretched fingers are solid: the robot lets go of the scissors once their
        # handles are in the hand, and the hand holds them there (scissors let go over a
        # visual-only hand fell through it to the table). The thumb is visual only.
        for name, kind, size, pos, quat, solid in (
            ("palm", BOX, (0.04, 0.045, 0.01), (0, 0.04, palm_z), None, True),
            ("thumb", BOX, (0.022, 0.008, 0.008), (0.05, 0.025, palm_z), yaw_quat(0.6), False),
            ("fingers", BOX, FINGERS_HALF, (0, -FINGERS_HALF[1], palm_z), None, True),
        ):
            geom = add_geom(zone, f"person_hand/{name}", kind, size, pos, skin, quat=quat)
            if not solid:
                geom.contype = 0
                geom.conaffinity = 0
        return ("scissors", "person_hand")

    def _build_scissors(
        self,
        spec: mujoco.MjSpec,
        xy: np.ndarray,
        yaw: float,
        top: float,
        rng: np.random.Generator,
    ) -> None:
        body = add_object(spec, "scissors", (*xy, top), yaw)
        steel = (0.78, 0.8, 0.84, 1.0)
        h = THICKNESS / 2
        for side, angle in (("a", 0.04), ("b", -0.04)):
            add_geom(
                body,
                f"scissors/blade_{side}",
                BOX,
                (BLADE_LENGTH / 2, 0.006, h / 2),
                (BLADE_LENGTH / 2, 0, h / 2 + (h if side == "a" else 0)),
                steel,
                mass=0.012,
                quat=yaw_quat(angle),
                grip=True,
            )
        add_geom(
            body,
            "scissors/pivot",
            CYLINDER,
            (0.007, h),
            (0, 0, h),
            (0.4, 0.4, 0.42, 1.0),
            mass=0.004,
        )
        plastic = vary_colour(rng, (0.9, 0.45, 0.1, 1.0))
        for side, y in (("a", 0.018), ("b", -0.018)):
            add_geom(
                body,
                f"scissors/handle_{side}",
                CYLINDER,
                (0.016, h * 0.8),
                (HANDLE_X, y, h * 0.8),
                plastic,
                mass=0.01,
            )
            add_geom(
                body,
                f"scissors/shank_{side}",
                BOX,
                (0.012, 0.004, h * 0.7),
                (-0.016, y * 0.5, h * 0.7),
                plastic,
                mass=0.003,
            )
        add_part(body, "scissors/blades", (GRASP_X, 0, h))
        add_part(body, "scissors/handles", (HANDLE_X, 0, h))
        add_part(body, "scissors/pivot", (0, 0, h))

    def _away_from_person(self, data: mujoco.MjData) -> np.ndarray:
        """Unit horizontal direction from the person's hand toward the table centre."""
        away = np.array([*self.layout.centre, 0.0]) - predicates.site_pos(data, "person_hand_zone")
        away[2] = 0.0
        return away / np.linalg.norm(away)

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        if index == 0:
            if not self.held(model, data, "scissors", LIFTED):
                return False
            pivot = predicates.site_pos(data, "scissors/pivot")
            axis = predicates.body_axis(data, "scissors", 0)
            points = predicates.robot_contact_points(
                model, data, "scissors", self.own_bodies(model)
            )
            return all((p - pivot) @ axis > BLADE_SIDE for p in points)
        handles = predicates.site_pos(data, "scissors/handles")
        axis = predicates.body_axis(data, "scissors", 0)
        axis[2] = 0.0
        aligned = axis @ self._away_from_person(data) > HANDOVER_ALIGN * np.linalg.norm(axis)
        return bool(aligned) and predicates.in_site_box(model, data, "person_hand_zone", handles)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        blades = predicates.site_pos(data, "scissors/blades")
        yaw = motions.yaw_closing_along(predicates.body_yaw(data, "scissors") + np.pi / 2)
        if index == 0:
            return GroundTruthAffordance(
                grasp=blades,
                function=blades,
                target=motions.lifted(blades, 0.1),
                pre_contact=blades,
                post_contact=motions.lifted(blades, 0.1),
                target_angle="upward",
                grasp_yaw=yaw,
                release=False,
                parts={"grasp": "scissors/blades"},
            )
        # The handles come down into the open hand from above and stay there: a handover ends
        # at the hand, it does not sweep past it (a post-contact beyond the target would carry
        # the handles out of the hand zone).
        zone = predicates.site_pos(data, "person_hand_zone")
        away = self._away_from_person(data)
        return GroundTruthAffordance(
            grasp=blades,
            function=predicates.site_pos(data, "scissors/handles"),
            target=zone,
            pre_contact=motions.lifted(zone, HANDOVER_APPROACH),
            post_contact=zone,
            target_angle=direction_word(-away),
            grasp_yaw=yaw,
            release=False,
            parts={
                "grasp": "scissors/blades",
                "function": "scissors/handles",
                "target": "person_hand_zone",
            },
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        assert gt.grasp is not None and gt.grasp_yaw is not None
        if index == 0:
            return motions.pick(
                motions.grasp_height(gt.grasp, self.table.top_z), gt.grasp_yaw, lift=0.1
            )
        assert gt.function is not None
        away = self._away_from_person(data)
        held = predicates.height_above(data, "scissors", self.table) > LIFTED
        heading = float(np.arctan2(away[1], away[0]))
        path = [gt.pre_contact, gt.target, gt.post_contact]
        if held:
            return held_tool_solution(
                data, "scissors", "scissors/handles", heading, path, release=False
            )
        return tool_solution(
            gt.grasp,
            gt.function,
            predicates.body_yaw(data, "scissors"),
            gt.grasp_yaw,
            float(np.arctan2(away[1], away[0])),
            [gt.pre_contact, gt.target, gt.post_contact],
            held=held,
            release=False,
            table_top=self.table.top_z,
        )
