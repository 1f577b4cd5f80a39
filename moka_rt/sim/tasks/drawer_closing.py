"""``drawer_closing``: push an open drawer (a slide joint in a low cabinet) closed."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions, predicates
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask
from moka_rt.sim.tasks.objects import BOX, add_geom, add_object, add_part
from moka_rt.sim.tasks.scene_task import SceneTask

CLOSED_TOLERANCE = 0.01
"""The drawer counts as closed within this distance (m) of fully in (TASKS.md: 1 cm)."""
OPEN_RANGE = (0.07, 0.11)
"""How far (m) the drawer starts open."""
SLIDE_TRAVEL = 0.16
"""Longest drawer travel (m)."""
CABINET = (0.20, 0.26, 0.085)
"""Cabinet outer depth, width, height (m)."""
HANDLE_REACH = 0.025
"""How far the handle stands out of the drawer front (m)."""
PUSH_OVERSHOOT = 0.01
"""The fingertip pushes this far (m) past the closed handle position."""
WALL = 0.008


class DrawerClosing(SceneTask):
    name = "drawer_closing"
    instruction = "Close the drawer."
    subtasks = (
        Subtask(
            instruction="Push the drawer closed.",
            object_grasped="",
            object_unattached="drawer",
            motion_direction="push the drawer front forward into the cabinet",
        ),
    )
    aliases = {  # noqa: RUF012
        "drawer": ("drawer front", "open drawer"),
        "cabinet": ("chest of drawers", "dresser"),
    }
    distractor_slots = ((-0.15, 0.2), (-0.15, -0.2), (0.15, -0.24))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        yaw = float(rng.uniform(-0.2, 0.2))
        xy = self.layout.xy(0.08 + rng.uniform(-0.02, 0.02), rng.uniform(-0.04, 0.04))
        depth, width, height = CABINET
        shade = rng.uniform(0.35, 0.55)
        wood = (shade, shade * 0.75, shade * 0.5, 1.0)
        cabinet = add_object(spec, "cabinet", (*xy, self.table.top_z), yaw, free=False)
        hx, hy = depth / 2, width / 2
        slabs = {
            "bottom": ((hx, hy, WALL / 2), (0, 0, WALL / 2)),
            "top": ((hx, hy, WALL / 2), (0, 0, height - WALL / 2)),
            "side_l": ((hx, WALL / 2, height / 2), (0, hy - WALL / 2, height / 2)),
            "side_r": ((hx, WALL / 2, height / 2), (0, -hy + WALL / 2, height / 2)),
            "back": ((WALL / 2, hy, height / 2), (hx - WALL / 2, 0, height / 2)),
        }
        for part, (half, pos) in slabs.items():
            add_geom(cabinet, f"cabinet/{part}", BOX, half, pos, wood)
        opened = float(rng.uniform(*OPEN_RANGE))
        self._build_drawer(cabinet, opened, wood)
        # The joint limit is the drawer's stop; the carcass would only snag the sliding box.
        spec.add_exclude(bodyname1="cabinet", bodyname2="drawer")
        return ("cabinet",)

    def _build_drawer(self, cabinet: mujoco.MjsBody, opened: float, wood: tuple) -> None:
        depth, width, height = CABINET
        # The body frame is the open pose; ``ref`` makes q = 0 the closed pose, q0 = opened.
        drawer = cabinet.add_body(name="drawer", pos=[-opened, 0, 0])
        slide = drawer.add_joint(
            name="drawer/slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-1, 0, 0]
        )
        slide.range = [0, SLIDE_TRAVEL]
        slide.ref = opened
        slide.damping = [8.0, 0, 0]
        slide.frictionloss = 0.5
        front_x = -depth / 2
        inner_w, inner_h = width / 2 - WALL - 0.002, (height - 2 * WALL) / 2 - 0.002
        z0 = WALL + 0.001
        front = (0.85, 0.82, 0.75, 1.0)
        add_geom(
            drawer,
            "drawer/front",
            BOX,
            (WALL / 2, width / 2 - 0.003, inner_h + 0.004),
            (front_x + WALL / 2, 0, z0 + inner_h),
            front,
            mass=0.12,
        )
        box_depth = depth - 2 * WALL - 0.01
        add_geom(
            drawer,
            "drawer/bottom",
            BOX,
            (box_depth / 2, inner_w, 0.003),
            (front_x + WALL + box_depth / 2, 0, z0 + 0.003),
            wood,
            mass=0.08,
        )
        for side, y in (("l", inner_w - 0.003), ("r", -inner_w + 0.003)):
            add_geom(
                drawer,
                f"drawer/side_{side}",
                BOX,
                (box_depth / 2, 0.003, inner_h * 0.6),
                (front_x + WALL + box_depth / 2, y, z0 + inner_h * 0.6),
                wood,
                mass=0.04,
            )
        handle_z = z0 + inner_h
        handle_x = front_x - HANDLE_REACH + 0.004
        metal = (0.7, 0.7, 0.72, 1.0)
        add_geom(
            drawer,
            "drawer/handle_bar",
            BOX,
            (0.004, 0.045, 0.006),
            (handle_x, 0, handle_z),
            metal,
            mass=0.01,
        )
        for side, y in (("l", 0.04), ("r", -0.04)):
            add_geom(
                drawer,
                f"drawer/handle_post_{side}",
                BOX,
                (HANDLE_REACH / 2, 0.004, 0.004),
                (front_x - HANDLE_REACH / 2, y, handle_z),
                metal,
                mass=0.005,
            )
        add_part(drawer, "drawer/handle", (handle_x - 0.004, 0, handle_z))
        add_part(drawer, "drawer/front_face", (front_x, 0, handle_z))

    def opening(self, data: mujoco.MjData) -> float:
        """How far the drawer is open (m); 0 is closed."""
        return predicates.joint_q(data, "drawer/slide")

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        return bool(self.opening(data) < CLOSED_TOLERANCE)

    def _push_axis(self, data: mujoco.MjData) -> np.ndarray:
        """Unit vector along which the drawer closes (world)."""
        x = predicates.body_axis(data, "cabinet", 0)
        return x / np.linalg.norm(x)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        axis = self._push_axis(data)
        target = predicates.site_pos(data, "drawer/handle")
        return GroundTruthAffordance(
            grasp=None,
            function=None,
            target=target,
            pre_contact=target - 0.06 * axis,
            post_contact=target + (self.opening(data) + PUSH_OVERSHOOT) * axis,
            target_angle="forward",
            release=True,
            parts={"target": "drawer/handle"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        axis = self._push_axis(data)
        # The fingers close across the push axis, so the hand's thin side faces the drawer.
        yaw = motions.yaw_closing_along(float(np.arctan2(axis[1], axis[0])) + np.pi / 2)
        return motions.push(gt.pre_contact, gt.target, gt.post_contact, yaw)
