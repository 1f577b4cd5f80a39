"""``flower_arrangement``: take the pink roses out of their holder and put their stems in a vase.

The roses stand upright in a holder, so a top-down grasp holds the stem and the stem hangs
straight down, ready to go into the vase opening. The grasp is just below the bloom: the bloom
(2.2 cm) sits between the closed fingers' bodies, under the hand, which a bigger head would hit.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions, placing, predicates
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask
from moka_rt.sim.tasks.distractors import vary_colour
from moka_rt.sim.tasks.objects import (
    BOX,
    CAPSULE,
    CYLINDER,
    SPHERE,
    add_geom,
    add_object,
    add_part,
    axis_quat,
)
from moka_rt.sim.tasks.scene_task import SceneTask

STEM_RADIUS = 0.005
STEM_LENGTH = 0.2
BLOOM_RADIUS = 0.011
"""Bloom radius (m): fits between the finger bodies (2.6 cm apart on a 1 cm stem)."""
GRASP_BELOW_TOP = 0.02
"""The stem is grasped this far (m) below its top: the pads end below the bloom and the hand's
underside (4.7 cm above the fingertip centre) stays above it."""
HOLDER_HEIGHT = 0.05
"""Height (m) of the rose holder: a thin square tube standing on the table, with a floor."""
HOLDER_WALL = 0.002
"""Wall thickness (m) of the holder tube. Its outside (7.6 mm from the stem's axis) stays under
the bloom in the top view, so the surface the top camera sees around the roses is the table the
holder stands on: that is where lifting puts the stem end, which the camera cannot see. A
6 cm block around the stem put it on the block's top, 4.4 cm too high."""
HOLE_HALF = 0.0056
"""Half width (m) of the holder's square hole: a snug fit, so a 1 cm stem leans at most
~1.5 degrees (0.6 mm play at the floor and at the top of the 5 cm walls). With 2 mm of play it
kept falling over to ~5 degrees for seconds after the scene was built, the bloom 20 cm up moved
by up to 17 mm between the top camera's frame and the grasp, and the descending jaws landed on
it."""
VASE_RADIUS = 0.032
"""Vase opening radius (m)."""
VASE_HEIGHT = 0.12
VASE_SEGMENTS = 12
INSERTED = 0.01
"""The stem end must be this far (m) below the rim, inside the opening radius."""
INSERT_DEPTH = 0.1
"""The stem end goes this far (m) below the rim, to just above the vase floor, before release."""


class FlowerArrangement(SceneTask):
    name = "flower_arrangement"
    instruction = "Grasp the pink roses and insert them into the vase."
    subtasks = (
        Subtask(
            instruction="Insert the pink roses into the vase.",
            object_grasped="roses",
            object_unattached="vase",
            motion_direction="lift the roses by the stem, move the stem end above the vase "
            "opening and lower it in",
        ),
    )
    aliases = {  # noqa: RUF012
        "roses": ("pink roses", "flowers", "bouquet", "rose"),
        "vase": ("flower vase", "pot"),
        "holder": ("flower holder", "stand", "flower stand"),
    }
    distractor_slots = ((0.13, -0.16), (-0.15, 0.14), (0.17, 0.0))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        holder_xy = self.layout.xy(
            -0.09 + rng.uniform(-0.02, 0.02), -0.12 + rng.uniform(-0.03, 0.03)
        )
        holder_yaw = float(rng.uniform(-0.4, 0.4))
        self._build_holder(spec, holder_xy, holder_yaw, top)
        self._build_roses(spec, holder_xy, float(rng.uniform(-np.pi, np.pi)), top, rng)
        vase_xy = self.layout.xy(0.08 + rng.uniform(-0.03, 0.03), 0.1 + rng.uniform(-0.03, 0.03))
        self._build_vase(spec, vase_xy, top, rng)
        return ("roses", "holder", "vase")

    def _build_holder(self, spec: mujoco.MjSpec, xy: np.ndarray, yaw: float, top: float) -> None:
        holder = add_object(spec, "holder", (*xy, top), yaw, free=False)
        hz, wall = HOLDER_HEIGHT / 2, HOLDER_WALL / 2
        outer = HOLE_HALF + HOLDER_WALL
        green = (0.25, 0.45, 0.3, 1.0)
        add_geom(holder, "holder/floor", BOX, (outer, outer, 0.003), (0, 0, 0.003), green)
        for name, half, pos in (
            ("xp", (wall, outer, hz), (HOLE_HALF + wall, 0, hz)),
            ("xn", (wall, outer, hz), (-HOLE_HALF - wall, 0, hz)),
            ("yp", (HOLE_HALF, wall, hz), (0, HOLE_HALF + wall, hz)),
            ("yn", (HOLE_HALF, wall, hz), (0, -HOLE_HALF - wall, hz)),
        ):
            add_geom(holder, f"holder/wall_{name}", BOX, half, pos, green)

    def _build_roses(
        self,
        spec: mujoco.MjSpec,
        xy: np.ndarray,
        yaw: float,
        top: float,
        rng: np.random.Generator,
    ) -> None:
        # Body origin at the stem end, standing on the holder's floor.
        roses = add_object(spec, "roses", (*xy, top + 0.006), yaw)
        stem_top = STEM_LENGTH
        add_geom(
            roses,
            "roses/stem",
            CAPSULE,
            (STEM_RADIUS,),
            rgba=(0.2, 0.5, 0.2, 1.0),
            mass=0.015,
            grip=True,
            fromto=(0, 0, STEM_RADIUS, 0, 0, stem_top),
        )
        pink = vary_colour(rng, (0.95, 0.5, 0.65, 1.0))
        bloom_z = stem_top + 0.008
        add_geom(roses, "roses/bloom", SPHERE, (BLOOM_RADIUS,), (0, 0, bloom_z), pink, mass=0.004)
        add_geom(
            roses,
            "roses/bud",
            SPHERE,
            (0.006,),
            (0.0, 0.0, bloom_z + 0.009),
            (0.9, 0.4, 0.55, 1.0),
            mass=0.001,
        )
        # A leaf low on the stem, clear of the fingers at the grasp height.
        add_geom(
            roses,
            "roses/leaf",
            BOX,
            (0.012, 0.002, 0.005),
            (0.012, 0, stem_top * 0.45),
            (0.25, 0.6, 0.25, 1.0),
            mass=0.001,
            quat=axis_quat((0, 1, 0), 0.6),
        )
        grasp_z = stem_top - GRASP_BELOW_TOP
        add_part(roses, "roses/stem", (0, 0, grasp_z))
        add_part(roses, "roses/stem_end", (0, 0, 0))
        add_part(roses, "roses/blooms", (0, 0, bloom_z))

    def _build_vase(
        self, spec: mujoco.MjSpec, xy: np.ndarray, top: float, rng: np.random.Generator
    ) -> None:
        vase = add_object(spec, "vase", (*xy, top), 0.0, free=False)
        glaze = vary_colour(rng, (0.3, 0.55, 0.75, 1.0))
        wall = 0.006
        add_geom(vase, "vase/base", CYLINDER, (VASE_RADIUS + wall, 0.004), (0, 0, 0.004), glaze)
        radius = VASE_RADIUS + wall / 2
        half_chord = radius * np.tan(np.pi / VASE_SEGMENTS) + wall / 2
        for i in range(VASE_SEGMENTS):
            angle = 2 * np.pi * i / VASE_SEGMENTS
            add_geom(
                vase,
                f"vase/wall_{i}",
                BOX,
                (wall / 2, half_chord, VASE_HEIGHT / 2),
                (radius * np.cos(angle), radius * np.sin(angle), VASE_HEIGHT / 2),
                glaze,
                quat=axis_quat((0, 0, 1), angle),
            )
        add_part(vase, "vase/opening", (0, 0, VASE_HEIGHT))

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        end = predicates.site_pos(data, "roses/stem_end")
        opening = predicates.site_pos(data, "vase/opening")
        inside = float(np.linalg.norm((end - opening)[:2])) < VASE_RADIUS
        return bool(inside and end[2] < opening[2] - INSERTED)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        opening = predicates.site_pos(data, "vase/opening")
        target = motions.lifted(opening, -INSERT_DEPTH)
        yaw = predicates.body_yaw(data, "holder")
        return GroundTruthAffordance(
            grasp=predicates.site_pos(data, "roses/stem"),
            function=predicates.site_pos(data, "roses/stem_end"),
            target=target,
            pre_contact=motions.lifted(opening, 0.04),
            post_contact=target,
            target_angle="downward",
            grasp_yaw=motions.yaw_closing_along(yaw),
            release=True,
            parts={"grasp": "roses/stem", "function": "roses/stem_end", "target": "vase/opening"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        return placing.place_solution(gt, self.table.top_z, lift=0.1)
