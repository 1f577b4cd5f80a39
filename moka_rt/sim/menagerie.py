"""The MuJoCo Menagerie's Franka Panda (with its meshes), used instead of the built-in one when
a Menagerie checkout is on the machine.

Nothing is downloaded: :func:`find_panda_xml` takes a local path (a Menagerie checkout, its
``franka_emika_panda`` folder or that folder's ``panda.xml``), or the ``MOKA_RT_MENAGERIE``
environment variable when no path is given. :func:`add_menagerie_panda` loads ``panda.xml``
with ``MjSpec`` (meshes and all) and attaches it at the robot's base with the names the rest of
the simulation uses (the built-in robot's: ``panda_link0``..``panda_link7``, ``panda_hand``,
``panda_leftfinger``/``panda_rightfinger``, ``panda_joint1``.., ``panda_finger_joint1``/``2``),
the ``ee`` site and ``wrist`` camera of :mod:`moka_rt.sim.panda`, and that module's actuators,
gripper drive, finger pads and collision classes, so control, grasping and segmentation work as
with the built-in robot. Menagerie's own actuators, tendon, equality, contact exclusions,
keyframe and light are dropped. Its kinematics are Franka's (the same as the built-in arm's), so
the differential IK keeps using the built-in kinematic model.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import mujoco

from moka_rt.sim import panda
from moka_rt.sim.errors import SimError

MENAGERIE_ENV = "MOKA_RT_MENAGERIE"
"""Environment variable naming a Menagerie checkout, read when no path is configured."""
PANDA_DIR = "franka_emika_panda"
PANDA_FILE = "panda.xml"
ROBOTS = ("builtin", "menagerie")
PREFIX = "panda_"
"""Prepended to every Menagerie name on attaching: ``link1`` -> ``panda_link1``."""
ARM_BODIES = tuple(f"link{i}" for i in range(8))
HAND_BODY = "hand"
FINGER_BODIES = {"left_finger": "leftfinger", "right_finger": "rightfinger"}
"""Menagerie's finger bodies -> the names that, prefixed, are the built-in robot's."""
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")

RobotAdder = Callable[[mujoco.MjSpec, tuple[float, float, float]], mujoco.MjsBody]
"""Adds a robot to a scene spec at a base position and returns its base body."""


class MenagerieError(SimError):
    """The Menagerie Panda was asked for and cannot be loaded."""


class MenagerieNotFoundError(MenagerieError):
    """No Menagerie ``franka_emika_panda/panda.xml`` at the configured path."""


class NotAMenageriePandaError(MenagerieError):
    """A ``panda.xml`` that lacks the bodies and joints of Menagerie's Panda."""


class UnknownRobotError(SimError):
    """A robot name other than ``builtin`` and ``menagerie``."""


def find_panda_xml(path: str | os.PathLike[str] | None = None) -> Path:
    """The Panda's ``panda.xml`` under ``path`` (else ``$MOKA_RT_MENAGERIE``).

    ``path`` may be the Menagerie checkout, its ``franka_emika_panda`` folder or the file.
    """
    if path is None or str(path) == "":
        path = os.environ.get(MENAGERIE_ENV, "")
        if not path:
            raise MenagerieNotFoundError(
                f"robot 'menagerie' needs a MuJoCo Menagerie checkout: set sim.menagerie_path "
                f"or the environment variable {MENAGERIE_ENV} to the folder that holds "
                f"{PANDA_DIR}/{PANDA_FILE}"
            )
    root = Path(path).expanduser()
    candidates = (root, root / PANDA_FILE, root / PANDA_DIR / PANDA_FILE)
    for candidate in candidates:
        if candidate.is_file() and candidate.name == PANDA_FILE:
            return candidate.resolve()
    raise MenagerieNotFoundError(
        f"no {PANDA_DIR}/{PANDA_FILE} at {root}: looked for "
        f"{', '.join(str(c) for c in candidates)} (expected a MuJoCo Menagerie checkout)"
    )


def load_panda_spec(xml: Path) -> mujoco.MjSpec:
    """Menagerie's Panda as a spec, checked for the bodies and joints that are mapped."""
    try:
        spec = mujoco.MjSpec.from_file(str(xml))
    except ValueError as error:
        raise NotAMenageriePandaError(f"{xml} does not load as a MuJoCo model: {error}") from None
    bodies = {body.name for body in spec.bodies}
    joints = {joint.name for joint in spec.joints}
    wanted_bodies = (*ARM_BODIES, HAND_BODY, *FINGER_BODIES)
    missing = [name for name in wanted_bodies if name not in bodies]
    missing += [name for name in (*ARM_JOINTS, *FINGER_JOINTS) if name not in joints]
    if missing:
        raise NotAMenageriePandaError(
            f"{xml} is not Menagerie's franka_emika_panda: missing {missing}; "
            f"it has bodies {sorted(bodies)} and joints {sorted(joints)}"
        )
    return spec


def _drop_drives_and_extras(spec: mujoco.MjSpec) -> None:
    """Remove what the built-in robot's drive replaces, and what belongs to Menagerie's scene."""
    elements = [*spec.actuators, *spec.tendons, *spec.equalities, *spec.excludes, *spec.keys]
    elements += list(spec.worldbody.lights)
    for element in elements:
        spec.delete(element)


def _adapt_bodies(spec: mujoco.MjSpec) -> None:
    """Gravity compensation, the built-in joint and collision settings, pads, finger names."""
    for body in spec.bodies:
        if body.name and body.name != "world":
            body.gravcomp = 1.0
    for index, name in enumerate(ARM_JOINTS):
        panda.configure_arm_joint(spec.joint(name), index)
    for name in FINGER_JOINTS:
        panda.configure_finger_joint(spec.joint(name))
    for body in spec.bodies:
        for geom in body.geoms:
            if geom.contype == 0 and geom.conaffinity == 0:
                continue  # a visual mesh
            # Menagerie's fingertip pads are boxes; the finger's other collision geom a mesh.
            if body.name in FINGER_BODIES and geom.type == mujoco.mjtGeom.mjGEOM_BOX:
                panda.configure_pad(geom)
            else:
                panda.configure_robot_geom(geom)
    for old, new in FINGER_BODIES.items():
        spec.body(old).name = new


def _absolute_mesh_files(spec: mujoco.MjSpec, xml: Path) -> None:
    """Mesh files relative to the Menagerie model, so they load once attached elsewhere."""
    mesh_dir = xml.parent / (spec.meshdir or "")
    missing = []
    for mesh in spec.meshes:
        if mesh.file and not Path(mesh.file).is_absolute():
            mesh.file = str(mesh_dir / mesh.file)
        if mesh.file and not Path(mesh.file).is_file():
            missing.append(mesh.file)
    if missing:
        raise NotAMenageriePandaError(
            f"{xml} names {len(missing)} mesh files that are not there, e.g. {missing[:3]} "
            f"(an incomplete checkout?)"
        )
    spec.meshdir = ""


def add_menagerie_panda(
    spec: mujoco.MjSpec, base_pos: tuple[float, float, float], xml: Path
) -> mujoco.MjsBody:
    """Attach Menagerie's Panda from ``xml`` to ``spec`` at ``base_pos``; see the module doc."""
    child = load_panda_spec(xml)
    # The scene's physics options rule; matching them keeps attach from warning about them.
    child.option.integrator = spec.option.integrator
    _drop_drives_and_extras(child)
    _absolute_mesh_files(child, xml)
    _adapt_bodies(child)
    frame = spec.worldbody.add_frame(pos=list(base_pos))
    base = frame.attach_body(child.body(ARM_BODIES[0]), PREFIX, "")
    # Added after attaching, so that the prefix does not rename them.
    panda.add_hand_frames(spec.body(PREFIX + HAND_BODY))
    panda.add_arm_actuators(spec)
    panda.add_gripper_drive(spec)
    return base


def robot_adder(robot: str = "builtin", menagerie_path: str | None = None) -> RobotAdder:
    """How to add the chosen robot to a scene; the Menagerie path is checked at once."""
    if robot == "builtin":
        return panda.add_panda
    if robot == "menagerie":
        xml = find_panda_xml(menagerie_path)
        load_panda_spec(xml)
        return lambda spec, base_pos: add_menagerie_panda(spec, base_pos, xml)
    raise UnknownRobotError(f"robot {robot!r} not found; robots: {list(ROBOTS)}")
