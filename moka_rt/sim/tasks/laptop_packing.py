"""``laptop_packing``: pull the charger plug out of the laptop's side port, then close the lid."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks import motions, predicates
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask
from moka_rt.sim.tasks.distractors import vary_colour
from moka_rt.sim.tasks.objects import BOX, CAPSULE, add_geom, add_object, add_part, axis_quat
from moka_rt.sim.tasks.placing import direction_word
from moka_rt.sim.tasks.scene_task import SceneTask

BASE = (0.2, 0.28, 0.018)
"""Laptop base depth (x), width (y), thickness (m); the hinge runs along the back edge (+x)."""
LID_THICKNESS = 0.008
LID_OPEN = np.deg2rad(100.0)
"""Initial lid angle (rad) from closed (TASKS.md: about 100 degrees)."""
LID_STOP_MARGIN = np.deg2rad(2.0)
"""The open stop lies this far past the initial angle: the lid leans back onto it."""
LID_CLOSED = np.deg2rad(10.0)
"""The lid counts as closed below this angle (TASKS.md: 10 degrees)."""
LID_PUSH_END = np.deg2rad(40.0)
"""The push follows the lid edge down to this angle; gravity closes the rest."""
PORT_X = -0.03
"""Port position along the base's depth (m, base frame), on the right (-y) side."""
PORT_DEPTH = 0.02
"""How deep (m) the plug's tip sits in the port."""
SLOT_HALF = (0.007, 0.005)
"""Half width (x) and half height (z) of the port slot (m)."""
SLOT_Z = 0.009
"""Slot centre height above the table (m)."""
UNPLUGGED = 0.04
"""The plug's tip must be more than this far (m) from the port mouth (TASKS.md: 4 cm)."""
PULL = 0.09
"""How far (m) the scripted pull draws the plug out along the port axis."""
PULL_TO = 0.2
"""Where (m along the port axis) the ground truth's pull ends: far enough that its tile is not
the plug's own tile (tiles are about 20 cm wide), so a reply's two tiles give the pull's axis."""
CORNER_INSET = 0.025
"""The pushed point of the lid's top edge lies this far (m) in from its -y corner, where the
laptop's outline (and so a mark) has a corner; the middle of the edge has no mark."""
HEAD_HALF = (0.011, 0.02, 0.013)
"""Plug head half extents (m): x across the port axis, y along it, z up. Longer along the axis
than across, so a grasp closes across it (squarer, the sampler chose diagonal grasps that
slipped under the pull)."""
TIP_CLEARANCE = (0.0025, 0.0015)
"""Gap (m) between the plug's tip and the slot's sides (x) and roof/floor (z): a pull a few
degrees off the port's axis still slides out."""
TIP_FRICTION = (0.3, 0.005, 0.0001)
"""A smooth metal tip in a smooth slot."""


class LaptopPacking(SceneTask):
    name = "laptop_packing"
    instruction = "Unplug the cable from the laptop, then close the lid."
    subtasks = (
        Subtask(
            instruction="Unplug the cable from the laptop.",
            object_grasped="plug",
            # Nothing is acted on: the plug is pulled from where it is (no target keypoint).
            object_unattached="",
            motion_direction="pull the plug straight out of the port, away from the laptop",
        ),
        Subtask(
            instruction="Close the laptop lid.",
            object_grasped="",
            object_unattached="laptop",
            motion_direction="push the top edge of the open lid toward the robot and down",
        ),
    )
    aliases = {  # noqa: RUF012
        "plug": ("cable", "charger", "charging cable", "connector", "power plug"),
        "laptop": ("computer", "notebook", "laptop lid", "lid"),
    }
    distractor_slots = ((-0.15, 0.21), (-0.16, -0.23), (0.17, -0.23))

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        top = self.table.top_z
        yaw = float(rng.uniform(-0.12, 0.12))
        # Off centre to the left: the plug's head then sits well inside a tile column of the top
        # view (at 0.03 it lay on a column boundary, and the pull's two tiles were often one).
        xy = self.layout.xy(0.0 + rng.uniform(-0.02, 0.02), 0.12 + rng.uniform(-0.02, 0.02))
        laptop = add_object(spec, "laptop", (*xy, top), yaw, free=False)
        shell = vary_colour(rng, (0.55, 0.57, 0.6, 1.0), 0.08)
        self._build_base(laptop, shell)
        self._build_lid(laptop, shell)
        # The hinge's limit is the closed stop; the lid resting on the base would only jitter.
        spec.add_exclude(bodyname1="laptop", bodyname2="laptop_lid")
        self._build_plug(spec, xy, yaw, top, rng)
        return ("laptop", "plug")

    def _build_base(self, laptop: mujoco.MjsBody, shell: list) -> None:
        dx, dy, dz = BASE[0] / 2, BASE[1] / 2, BASE[2] / 2
        # The right-hand strip (-y) that holds the port is built around a slot.
        add_geom(
            laptop,
            "laptop/base",
            BOX,
            (dx, dy - PORT_DEPTH / 2, dz),
            (0, PORT_DEPTH / 2, dz),
            shell,
        )
        add_geom(
            laptop,
            "laptop/keyboard",
            BOX,
            (dx * 0.8, dy * 0.8, 0.0005),
            (-0.01, 0, 2 * dz + 0.0005),
            (0.15, 0.15, 0.17, 1.0),
        )
        sx, sz = SLOT_HALF
        strip_y = -dy + PORT_DEPTH / 2
        bottom = SLOT_Z - sz
        top = 2 * dz - (SLOT_Z + sz)
        add_geom(
            laptop,
            "laptop/port_floor",
            BOX,
            (dx, PORT_DEPTH / 2, bottom / 2),
            (0, strip_y, bottom / 2),
            shell,
        )
        add_geom(
            laptop,
            "laptop/port_roof",
            BOX,
            (dx, PORT_DEPTH / 2, top / 2),
            (0, strip_y, 2 * dz - top / 2),
            shell,
        )
        back_len = dx - (PORT_X + sx)
        front_len = (PORT_X - sx) + dx
        add_geom(
            laptop,
            "laptop/port_back",
            BOX,
            (back_len / 2, PORT_DEPTH / 2, sz),
            (dx - back_len / 2, strip_y, SLOT_Z),
            shell,
        )
        add_geom(
            laptop,
            "laptop/port_front",
            BOX,
            (front_len / 2, PORT_DEPTH / 2, sz),
            (-dx + front_len / 2, strip_y, SLOT_Z),
            shell,
        )
        add_part(laptop, "laptop/port", (PORT_X, -dy, SLOT_Z))

    def _build_lid(self, laptop: mujoco.MjsBody, shell: list) -> None:
        dx = BASE[0] / 2
        # Body frame at the hinge in the open pose; ``ref`` makes q the angle from closed.
        lid = laptop.add_body(
            name="laptop_lid", pos=[dx, 0, BASE[2]], quat=axis_quat((0, 1, 0), LID_OPEN)
        )
        hinge = lid.add_joint(name="laptop/hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        # Gravity holds the open lid against its stop, just past upright; the hinge's friction
        # is low enough that a lid pushed below about 80 degrees falls shut by itself, as a push
        # at the edge's own height can only tip it about 30 degrees forward before the finger
        # passes over the edge.
        hinge.range = [0, LID_OPEN + LID_STOP_MARGIN]
        hinge.ref = LID_OPEN
        hinge.damping = [0.05, 0, 0]
        hinge.frictionloss = 0.03
        add_geom(
            lid,
            "laptop/lid",
            BOX,
            (dx, BASE[1] / 2, LID_THICKNESS / 2),
            (-dx, 0, LID_THICKNESS / 2),
            shell,
            mass=0.3,
        )
        add_geom(
            lid,
            "laptop/screen",
            BOX,
            (dx * 0.9, BASE[1] / 2 * 0.9, 0.0005),
            (-dx, 0, -0.0005),
            (0.1, 0.12, 0.2, 1.0),
            mass=0.005,
        )
        add_part(lid, "laptop/lid_edge", (-2 * dx, 0, LID_THICKNESS / 2))
        corner_y = -(BASE[1] / 2 - CORNER_INSET)
        add_part(lid, "laptop/lid_corner", (-2 * dx, corner_y, LID_THICKNESS / 2))
        add_part(lid, "laptop/hinge", (0, 0, 0))

    def _build_plug(
        self,
        spec: mujoco.MjSpec,
        xy: np.ndarray,
        yaw: float,
        top: float,
        rng: np.random.Generator,
    ) -> None:
        # Plug frame: +y into the port. Its head touches the laptop's side when plugged in.
        dy = BASE[1] / 2
        c, s = np.cos(yaw), np.sin(yaw)
        _, hy, hz = HEAD_HALF
        local = np.array([PORT_X, -dy - hy])
        pos = xy + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
        plug = add_object(spec, "plug", (*pos, top), yaw)
        black = vary_colour(rng, (0.12, 0.12, 0.13, 1.0), 0.04)
        add_geom(plug, "plug/head", BOX, HEAD_HALF, (0, 0, hz), black, mass=0.025, grip=True)
        sx, sz = SLOT_HALF
        cx, cz = TIP_CLEARANCE
        add_geom(
            plug,
            "plug/tip",
            BOX,
            (sx - cx, PORT_DEPTH / 2, sz - cz),
            (0, hy + PORT_DEPTH / 2, SLOT_Z),
            (0.75, 0.75, 0.7, 1.0),
            mass=0.003,
            friction=TIP_FRICTION,
        )
        add_geom(
            plug,
            "plug/cable",
            CAPSULE,
            (0.004,),
            rgba=black,
            mass=0.01,
            fromto=(0, -hy, 0.004, 0, -hy - 0.1, 0.004),
        )
        add_part(plug, "plug/head", (0, 0, hz + 0.002))
        add_part(plug, "plug/tip", (0, hy + PORT_DEPTH, SLOT_Z))

    def lid_angle(self, data: mujoco.MjData) -> float:
        """Lid angle (rad) from closed."""
        return predicates.joint_q(data, "laptop/hinge")

    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        if index == 0:
            tip = predicates.site_pos(data, "plug/tip")
            return bool(np.linalg.norm(tip - predicates.site_pos(data, "laptop/port")) > UNPLUGGED)
        return bool(self.lid_angle(data) < LID_CLOSED)

    def _axes(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The laptop's forward (+x, toward the hinge) and port-outward (-y) world directions."""
        return predicates.body_axis(data, "laptop", 0), -predicates.body_axis(data, "laptop", 1)

    def _lid_edge_at(self, data: mujoco.MjData, angle: float) -> np.ndarray:
        forward, _ = self._axes(data)
        hinge = predicates.site_pos(data, "laptop/hinge")
        radius = BASE[0] + LID_THICKNESS / 2
        corner = predicates.site_pos(data, "laptop/lid_corner")
        side = corner - predicates.site_pos(data, "laptop/lid_edge")
        up = np.array([0, 0, np.sin(angle)])
        return hinge + side + radius * (-np.cos(angle) * forward + up)

    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        forward, outward = self._axes(data)
        if index == 0:
            head = predicates.site_pos(data, "plug/head")
            # The plug is pulled from where it is: no target on the laptop (no mark lies at the
            # port, and the pull needs none), the two tiles along the port's axis at its height.
            return GroundTruthAffordance(
                grasp=head,
                function=head,
                target=None,
                pre_contact=head,
                post_contact=head + PULL_TO * outward,
                target_angle=direction_word(outward),
                grasp_yaw=motions.yaw_closing_along(predicates.body_yaw(data, "plug")),
                release=True,
                parts={"grasp": "plug/head", "function": "plug/head"},
            )
        edge = predicates.site_pos(data, "laptop/lid_corner")
        return GroundTruthAffordance(
            grasp=None,
            function=None,
            target=edge,
            pre_contact=edge + 0.05 * forward,
            post_contact=self._lid_edge_at(data, LID_PUSH_END),
            target_angle=direction_word(-forward),
            release=True,
            parts={"target": "laptop/lid_corner"},
        )

    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        gt = self.ground_truth(model, data, index)
        assert gt.pre_contact is not None and gt.post_contact is not None
        if index == 0:
            assert gt.grasp is not None and gt.grasp_yaw is not None
            grasp = motions.grasp_height(gt.grasp - np.array([0, 0, 0.006]), self.table.top_z)
            _, outward = self._axes(data)
            end = np.array([*(gt.grasp + PULL * outward)[:2], grasp[2]])
            return [
                *motions.pick(grasp, gt.grasp_yaw, lift=0.0)[:3],
                EEWaypoint(end, gt.grasp_yaw, motions.CLOSED, settle_s=0.2, max_speed=0.05),
                *motions.release(end, gt.grasp_yaw),
            ]
        assert gt.target is not None
        forward, _ = self._axes(data)
        yaw = motions.yaw_closing_along(float(np.arctan2(forward[1], forward[0])) + np.pi / 2)
        return motions.push(gt.pre_contact, gt.target, gt.post_contact, yaw)
