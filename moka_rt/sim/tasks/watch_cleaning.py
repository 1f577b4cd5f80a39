"""``watch_cleaning``: the watch into an ultrasonic cleaner's tank, then press its button."""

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
)
from moka_rt.sim.tasks.scene_task import SceneTask

TANK_INNER = (0.15, 0.125)
"""Tank inner length and width (m): the 10.6 cm strap fits along either."""
TANK_DEPTH = 0.05
PANEL_HALF = (0.03, 0.045, 0.03)
"""Half extents (m) of the control panel block in front of the tank (cleaner -x) that carries
the button: off the line of the hand's long side while the watch goes into the tank."""
BUTTON_RADIUS = 0.012
BUTTON_PROTRUSION = 0.008
"""How far (m) the button stands above the panel at rest."""
BUTTON_TRAVEL = 0.012
"""Longest button travel (m)."""
BUTTON_PRESSED = 0.004
"""Travel (m) beyond which the button counts as pressed (latched once reached)."""
BUTTON_SPRING = 300.0
"""Button spring stiffness (N/m): about 1.2 N to reach the threshold."""
PRESS_DEPTH = 0.006
"""The scripted fingertip goes this far (m) below the button's top (the pads reach 9 mm lower)."""


class WatchCleaning(SceneTask):
    name = "watch_cleaning"
    instruction = "Put the watch into the ultrasonic cleaner, then press its power button."
    subtasks = (
        Subtask(
            instruction="Put the watch into the ultrasonic cleaner's tank.",
            object_grasped="watch",
            object_unattached="cleaner",
            motion_direction="lift the watch and lower it into the tank",
        ),
        Subtask(
            instruction="Press the power button of the ultrasonic cleaner.",
            object_grasped="",
            object_unattached="power_button",
            motion_direction="move down onto the button and press it",
        ),
    )
    aliases = {  # noqa: RUF012
        "watch": ("wristwatch", "wrist watch"),
        "cleaner": ("ultrasonic cleaner", "cleaning machine", "ultrasonic bath"),
        "power_button": ("power button", "button", "cleaner button"),
    }
    distractor_slots = ((-0.13, 0.15), (0.16, -0.2), (-0.16, 0.02))

    def reset_latches(self) -> None:
        self._pressed = False

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        watch = add_object(
            spec,
            "watch",
            (
                *self.layout.xy(-0.1 + rng.uniform(-0.02, 0.02), -0.12 + rng.uniform(-0.03, 0.03)),
                top,
            ),
            float(rng.uniform(-0.5, 0.5)),
        )
        gold = vary_colour(rng, (0.8, 0.65, 0.3, 1.0))
        add_geom(
            watch, "watch/face", CYLINDER, (0.02, 0.008), (0, 0, 0.008), gold, mass=0.03, grip=True
        )
        add_geom(
            watch,
            "watch/glass",
            CYLINDER,
            (0.016, 0.0005),
            (0, 0, 0.0165),
            (0.9, 0.95, 1.0, 1.0),
            mass=0.001,
        )
        strap = vary_colour(rng, (0.25, 0.18, 0.12, 1.0))
        for side, y in (("a", 0.036), ("b", -0.036)):
            add_geom(
                watch,
                f"watch/strap_{side}",
                BOX,
                (0.01, 0.017, 0.003),
                (0, y, 0.003),
                strap,
                mass=0.005,
            )
        add_part(watch, "watch/face", (0, 0, 0.009))
        add_part(watch, "watch/bottom", (0, 0, 0))
        self._build_cleaner(spec, rng)
        return ("watch", "cleaner")

    def _build_cleaner(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> None:
        xy = self.layout.xy(0.07 + rng.uniform(-0.02, 0.02), 0.1 + rng.uniform(-0.02, 0.02))
        cleaner = add_object(
            spec, "cleaner", (*xy, self.table.top_z), float(rng.uniform(-0.2, 0.2)), free=False
        )
        steel = vary_colour(rng, (0.72, 0.74, 0.78, 1.0), 0.04)
        add_open_box(cleaner, "cleaner", TANK_INNER, TANK_DEPTH, steel, wall=0.008, mass=1.0)
        cleaner.add_site(
            name="cleaner/tank",
            type=BOX,
            pos=[0, 0, 0.006 + TANK_DEPTH / 2],
            size=[TANK_INNER[0] / 2, TANK_INNER[1] / 2, TANK_DEPTH / 2],
            group=4,
        )
        px, _, pz = PANEL_HALF
        panel_x = -(TANK_INNER[0] / 2 + 0.008 + px)
        add_geom(
            cleaner, "cleaner/panel", BOX, PANEL_HALF, (panel_x, 0, pz), (0.3, 0.32, 0.36, 1.0)
        )
        button = cleaner.add_body(name="power_button", pos=[panel_x, 0, 2 * pz])
        slide = button.add_joint(
            name="cleaner/button_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, -1]
        )
        slide.range = [0, BUTTON_TRAVEL]
        slide.stiffness = [BUTTON_SPRING, 0, 0]
        slide.damping = [1.0, 0, 0]
        add_geom(
            button,
            "cleaner/button",
            CYLINDER,
            (BUTTON_RADIUS, (BUTTON_PROTRUSION + BUTTON_TRAVEL) / 2),
            (0, 0, (BUTTON_PROTRUSION - BUTTON_TRAVEL) / 2),
            (0.1, 0.75, 0.25, 1.0),
            mass=0.01,
        )
        add_part(button, "cleaner/button", (0, 0, BUTTON_PROTRUSION))
        # The button slides into the panel; only the joint limit stops it.
        spec.add_exclude(bodyname1="cleaner", bodyname2="power_button")

    def button_travel(self, data: mujoco.MjData) -> float:
        """How far (m) the button is pushed in."""
        return predicates.joint_q(data, "cleaner/button_slide")

    def on_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if self.button_travel(data) > BUTTON_PRESSED:
            self._pressed = True

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        if index == 0:
            watch = predicates.body_pos(data, "watch")
            return predicates.in_site_box(model, data, "cleaner/tank", watch, margin=0.002) and (
                predicates.is_resting(data, "watch")
            )
        self.on_step(model, data)
        return self._pressed

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        if index == 0:
            return placing.place_affordance(
                predicates.site_pos(data, "watch/face"),
                motions.yaw_closing_along(predicates.body_yaw(data, "watch")),
                predicates.site_pos(data, "watch/bottom"),
                predicates.site_pos(data, "cleaner/inside"),
                {"grasp": "watch/face", "function": "watch/bottom", "target": "cleaner/inside"},
            )
        button = predicates.site_pos(data, "cleaner/button")
        return GroundTruthAffordance(
            grasp=None,
            function=None,
            target=button,
            pre_contact=motions.lifted(button, 0.06),
            post_contact=motions.lifted(button, 0.06),
            target_angle="downward",
            release=True,
            parts={"target": "cleaner/button"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        if index == 0:
            # Strap (watch y) along either side of the tank: the smallest turn (|turn| <= pi/4).
            square = predicates.body_yaw(data, "cleaner") - predicates.body_yaw(data, "watch")
            turn = float((square + np.pi / 4) % (np.pi / 2) - np.pi / 4)
            return placing.place_solution(gt, self.table.top_z, turn=turn)
        assert gt.target is not None
        yaw = motions.yaw_closing_along(predicates.body_yaw(data, "cleaner"))
        press = motions.lifted(gt.target, -PRESS_DEPTH)
        return [
            EEWaypoint(gt.pre_contact, yaw, motions.CLOSED, settle_s=0.3),
            EEWaypoint(press, yaw, motions.CLOSED, settle_s=0.4, max_speed=0.05),
            EEWaypoint(gt.post_contact, yaw, motions.CLOSED, max_speed=motions.FINE_SPEED),
        ]
