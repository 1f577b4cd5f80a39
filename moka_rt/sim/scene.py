"""The fixed part of every scene: floor, table, robot, lights, cameras and physics options.

World frame: the robot's base sits at the table's near edge at ``(0, 0, TABLE_TOP_Z)``; +x points
away from the robot across the table, +y to the robot's left, +z up. The ``top`` camera looks
straight down with the far side of the table at the top of the image (world +y to the image's
left), ``front`` looks back at the robot from beyond the far edge, ``wrist`` rides on the hand.
A task adds its objects with :meth:`Task.build`; every direct child of the world body that the
task adds is one named object.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from moka_rt.sim import panda
from moka_rt.sim.tasks.base import TableFrame, Task

TABLE_TOP_Z = 0.4
TABLE_X = (0.1, 0.9)
"""The table top's extent along x (m); the robot stands just before its near edge."""
TABLE_Y = (-0.45, 0.45)
TABLE_THICKNESS = 0.04
PLACEMENT = TableFrame(top_z=TABLE_TOP_Z, x_min=0.3, x_max=0.75, y_min=-0.3, y_max=0.3)
"""Where tasks place their objects: in reach of a top-down grasp and in the top camera's view."""
ROBOT_BASE = (0.0, 0.0, TABLE_TOP_Z)
TOP_CAMERA_HEIGHT = 1.05
"""Above the table top (m): the whole table top fits in a 45 degree vertical field of view."""
FIXED_BODIES = ("table", panda.BASE_BODY)
CAMERAS = ("top", "front", panda.WRIST_CAMERA)


@dataclass(frozen=True)
class SceneSpec:
    """A scene ready to compile, with the names of the objects the task added."""

    spec: mujoco.MjSpec
    table: TableFrame
    objects: tuple[str, ...]


def look_at_quat(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Orientation of a MuJoCo camera at ``position`` looking at ``target``, world z up."""
    backward = np.asarray(position, dtype=float) - np.asarray(target, dtype=float)
    backward /= np.linalg.norm(backward)
    right = np.cross([0.0, 0.0, 1.0], backward)
    right /= np.linalg.norm(right)
    up = np.cross(backward, right)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, backward]).reshape(9))
    return quat


def _set_options(spec: mujoco.MjSpec, render_size: tuple[int, int]) -> None:
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Objects at rest sleep (MuJoCo skips them) until an awake body touches them; the
    # actuated arm never sleeps. Most of a scene rests most of the time: the task scenes'
    # bare physics ran 1.2-4.6x faster with it, and the evaluation's outcomes did not change.
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.visual.global_.offwidth, spec.visual.global_.offheight = render_size
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0
    spec.visual.map.znear = 0.005
    spec.visual.map.zfar = 5.0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.stat.extent = 2.0
    spec.stat.center = [0.5, 0.0, TABLE_TOP_Z]


def _add_furniture(spec: mujoco.MjSpec) -> None:
    world = spec.worldbody
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.05],
        rgba=[0.55, 0.56, 0.58, 1],
    )
    table = world.add_body(name="table")
    half_x = (TABLE_X[1] - TABLE_X[0]) / 2
    half_y = (TABLE_Y[1] - TABLE_Y[0]) / 2
    table.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half_x, half_y, TABLE_THICKNESS / 2],
        pos=[TABLE_X[0] + half_x, 0.0, TABLE_TOP_Z - TABLE_THICKNESS / 2],
        rgba=[0.78, 0.70, 0.58, 1],
        friction=[0.6, 0.005, 0.0001],
    )
    table.add_geom(
        name="robot_stand",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.1, 0.1, TABLE_TOP_Z / 2],
        pos=[0.0, 0.0, TABLE_TOP_Z / 2],
        rgba=[0.3, 0.3, 0.32, 1],
    )
    for index, (x, y) in enumerate(
        [
            (TABLE_X[0] + 0.03, TABLE_Y[0] + 0.03),
            (TABLE_X[0] + 0.03, TABLE_Y[1] - 0.03),
            (TABLE_X[1] - 0.03, TABLE_Y[0] + 0.03),
            (TABLE_X[1] - 0.03, TABLE_Y[1] - 0.03),
        ]
    ):
        table.add_geom(
            name=f"table_leg{index}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.025, 0.025, (TABLE_TOP_Z - TABLE_THICKNESS) / 2],
            pos=[x, y, (TABLE_TOP_Z - TABLE_THICKNESS) / 2],
            rgba=[0.5, 0.42, 0.33, 1],
        )
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.5, 0.0, 3.0],
        dir=[0.2, 0.1, -1.0],
        diffuse=[0.6, 0.6, 0.6],
        specular=[0.1, 0.1, 0.1],
        castshadow=False,
    )


def _add_cameras(spec: mujoco.MjSpec) -> None:
    centre_x = (TABLE_X[0] + TABLE_X[1]) / 2
    # Image up = world +x, image right = world -y: a MuJoCo camera turned -90 degrees about z.
    spec.worldbody.add_camera(
        name="top",
        pos=[centre_x, 0.0, TABLE_TOP_Z + TOP_CAMERA_HEIGHT],
        quat=[math.cos(-math.pi / 4), 0.0, 0.0, math.sin(-math.pi / 4)],
        fovy=45.0,
    )
    front = np.array([1.45, 0.0, TABLE_TOP_Z + 0.75])
    spec.worldbody.add_camera(
        name="front",
        pos=list(front),
        quat=list(look_at_quat(front, np.array([0.45, 0.0, TABLE_TOP_Z]))),
        fovy=55.0,
    )


def build_scene(
    task: Task | None,
    rng: np.random.Generator,
    render_size: tuple[int, int] = (640, 480),
    add_robot: Callable[[mujoco.MjSpec, tuple[float, float, float]], object] = panda.add_panda,
) -> SceneSpec:
    """The spec of the table scene with ``task``'s objects (an empty table when ``None``).

    ``add_robot`` puts the Panda at the base position: the built-in one by default, or e.g.
    :func:`moka_rt.sim.menagerie.robot_adder`'s Menagerie Panda.
    """
    spec = mujoco.MjSpec()
    spec.modelname = task.name if task is not None else "empty_table"
    spec.compiler.degree = False
    _set_options(spec, render_size)
    _add_furniture(spec)
    add_robot(spec, ROBOT_BASE)
    _add_cameras(spec)
    before = {body.name for body in spec.worldbody.bodies}
    if task is not None:
        task.build(spec, PLACEMENT, rng)
    objects = tuple(body.name for body in spec.worldbody.bodies if body.name not in before)
    return SceneSpec(spec=spec, table=PLACEMENT, objects=objects)
