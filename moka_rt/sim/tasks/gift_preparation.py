"""``gift_preparation``: a loosely jointed golden filler, then a perfume bottle, into a gift box."""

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
    add_geom,
    add_object,
    add_open_box,
    add_part,
    axis_quat,
)
from moka_rt.sim.tasks.scene_task import SceneTask

BOX_INNER = (0.16, 0.16)
"""Gift box inner size (m)."""
BOX_DEPTH = 0.06
SPOT_OFFSET = 0.04
"""The filler goes this far (m) to one side of the box centre."""
BOX_WALL = 0.006
"""Wall thickness (m) of the gift box (``add_open_box``'s default)."""
CORE_RADIUS = 0.013
STRAND_ANGLES = (0.0, 2.7, -2.7)
"""Headings (rad) of the filler's strands around its core: none crosses the finger path (+-y)."""
PERFUME_HALF = (0.02, 0.02, 0.035)
"""Half extents (m) of the perfume bottle's body."""
PERFUME_GRASP_Z = 0.06
"""Grasp height (m) on the bottle: the hand clears the cap above."""


def add_filler(spec: mujoco.MjSpec, xy: np.ndarray, yaw: float, top_z: float, rgba: list) -> None:
    """A golden shred bundle: a core capsule with strands on damped, springy ball joints."""
    core = add_object(spec, "filler", (*xy, top_z), yaw)
    add_geom(
        core,
        "filler/core",
        CAPSULE,
        (CORE_RADIUS,),
        rgba=rgba,
        mass=0.012,
        grip=True,
        fromto=(-0.016, 0, CORE_RADIUS, 0.016, 0, CORE_RADIUS),
    )
    for i, angle in enumerate(STRAND_ANGLES):
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        root = direction * (CORE_RADIUS + 0.012)
        strand = core.add_body(
            name=f"filler_strand_{i}",
            pos=[root[0], root[1], 0.006],
            quat=axis_quat((0, 0, 1), angle),
        )
        joint = strand.add_joint(name=f"filler/strand_{i}", type=mujoco.mjtJoint.mjJNT_BALL)
        joint.stiffness = [0.002, 0, 0]
        joint.damping = [0.001, 0, 0]
        add_geom(
            strand,
            f"filler/strand_{i}",
            CAPSULE,
            (0.005,),
            rgba=rgba,
            mass=0.003,
            fromto=(0.005, 0, 0, 0.045, 0, 0),
        )
    add_part(core, "filler/core", (0, 0, CORE_RADIUS))
    add_part(core, "filler/bottom", (0, 0, 0))


def add_perfume(spec: mujoco.MjSpec, xy: np.ndarray, yaw: float, top_z: float, rgba: list) -> None:
    """A square perfume bottle with a neck and a cap."""
    body = add_object(spec, "perfume", (*xy, top_z), yaw)
    hz = PERFUME_HALF[2]
    add_geom(body, "perfume/bottle", BOX, PERFUME_HALF, (0, 0, hz), rgba, mass=0.1, grip=True)
    add_geom(
        body,
        "perfume/neck",
        CYLINDER,
        (0.007, 0.005),
        (0, 0, 2 * hz + 0.005),
        (0.8, 0.8, 0.82, 1.0),
        mass=0.005,
    )
    add_geom(
        body,
        "perfume/cap",
        BOX,
        (0.011, 0.011, 0.009),
        (0, 0, 2 * hz + 0.019),
        (0.85, 0.7, 0.3, 1.0),
        mass=0.01,
    )
    add_part(body, "perfume/bottle", (0, 0, PERFUME_GRASP_Z))
    add_part(body, "perfume/bottom", (0, 0, 0))


class GiftPreparation(SceneTask):
    name = "gift_preparation"
    instruction = "Put the golden filler in the gift box, then put the perfume in the gift box."
    subtasks = (
        Subtask(
            instruction="Put the golden filler in the gift box.",
            object_grasped="filler",
            object_unattached="gift_box",
            motion_direction="lift the filler and lower it into the open box",
        ),
        Subtask(
            instruction="Put the perfume in the gift box.",
            object_grasped="perfume",
            object_unattached="gift_box",
            motion_direction="lift the perfume bottle and lower it into the open box",
        ),
    )
    aliases = {  # noqa: RUF012
        "filler": ("golden filler", "gift filler", "shredded paper", "crinkle paper"),
        "perfume": ("perfume bottle", "fragrance", "bottle"),
        "gift_box": ("gift box", "box", "present box"),
    }
    distractor_slots = ((0.14, -0.19), (-0.16, 0.22), (0.0, -0.22))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        add_filler(
            spec,
            self.layout.xy(-0.11 + rng.uniform(-0.02, 0.02), -0.12 + rng.uniform(-0.03, 0.03)),
            float(rng.uniform(-0.4, 0.4)),
            top,
            vary_colour(rng, (0.9, 0.75, 0.2, 1.0)),
        )
        add_perfume(
            spec,
            self.layout.xy(-0.12 + rng.uniform(-0.02, 0.02), 0.06 + rng.uniform(-0.03, 0.03)),
            float(rng.uniform(-0.5, 0.5)),
            top,
            vary_colour(rng, (0.85, 0.4, 0.6, 1.0)),
        )
        gift = add_object(
            spec,
            "gift_box",
            (*self.layout.xy(0.09 + rng.uniform(-0.02, 0.02), 0.1 + rng.uniform(-0.03, 0.03)), top),
            float(rng.uniform(-0.2, 0.2)),
        )
        add_open_box(
            gift,
            "gift_box",
            BOX_INNER,
            BOX_DEPTH,
            vary_colour(rng, (0.75, 0.15, 0.2, 1.0)),
            mass=0.4,
        )
        return ("filler", "perfume", "gift_box")

    def _inside(self, model: mujoco.MjModel, data: mujoco.MjData, body: str) -> bool:
        return predicates.in_site_box(
            model, data, "gift_box/footprint", predicates.body_pos(data, body), margin=0.003
        )

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        return self._inside(model, data, ("filler", "perfume")[index])

    def _spot(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> np.ndarray:
        """Where the object goes: the filler to one side of the box centre; the perfume onto
        the box floor where there is most room, away from the filler as it lies and from the
        walls. Beside the filler (the old spot, opposite the filler's) the nearest mark was on
        a wall or on the filler and the perfume was put on the wall; the box's inside mark, the
        deepest point of its visible mask, lies where there is most room."""
        centre = predicates.site_pos(data, "gift_box/inside")
        side = predicates.body_axis(data, "gift_box", 1)
        side[2] = 0.0
        if index == 0:
            return centre - SPOT_OFFSET * side
        rotation = data.body("gift_box").xmat.reshape(3, 3)
        local = (self._filler_points(model, data) - centre) @ rotation
        outer = np.array(BOX_INNER) / 2 + BOX_WALL
        grid = np.stack(
            np.meshgrid(*(np.linspace(-h, h, 33) for h in np.array(BOX_INNER) / 2)), axis=-1
        ).reshape(-1, 2)
        room = np.min(np.linalg.norm(grid[:, None, :] - local[None, :, :2], axis=2), axis=1)
        room = np.minimum(room, np.min(outer - np.abs(grid), axis=1))
        return centre + rotation[:, :2] @ grid[int(np.argmax(room))]

    def _filler_points(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """World points along the filler's core and strands (its capsules' axes)."""
        points = []
        for geom in range(model.ngeom):
            if not model.geom(geom).name.startswith("filler/"):
                continue
            axis = data.geom_xmat[geom].reshape(3, 3)[:, 2] * model.geom_size[geom][1]
            points += [data.geom_xpos[geom] + t * axis for t in np.linspace(-1, 1, 5)]
        return np.array(points)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        name = ("filler", "perfume")[index]
        grasp_part = ("filler/core", "perfume/bottle")[index]
        # The filler's core lies along its x: close across it (its y).
        yaw = predicates.body_yaw(data, name) + (np.pi / 2 if index == 0 else 0.0)
        return placing.place_affordance(
            predicates.site_pos(data, grasp_part),
            motions.yaw_closing_along(yaw),
            predicates.site_pos(data, f"{name}/bottom"),
            self._spot(model, data, index),
            {"grasp": grasp_part, "function": f"{name}/bottom", "target": "gift_box/inside"},
            self._floor(data, index),
        )

    def _floor(self, data: mujoco.MjData, index: int) -> tuple[float, ...]:
        """The box floor where the object's centre may go and it lies inside: the inner
        area less the object's half width on every side."""
        centre = predicates.site_pos(data, "gift_box/inside")
        margin = (CORE_RADIUS + 0.012, max(PERFUME_HALF[:2]))[index] + 0.005
        half_x, half_y = (h / 2 - margin for h in BOX_INNER)
        yaw = predicates.body_yaw(data, "gift_box")
        return (float(centre[0]), float(centre[1]), yaw, half_x, half_y)

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        return placing.place_solution(self.ground_truth(model, data, index), self.table.top_z)
