"""Builders for the primitive-geom objects the task scenes are made of.

Every object is one body that is a direct child of the world body and whose name is the object
name; free objects get a freejoint ``<object>/free``; named parts are sites ``<object>/<part>``
(rendering group 4, so cameras do not see them). Geoms are named ``<object>/<geom>``.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

GRIP_FRICTION = (1.5, 0.02, 0.002)
"""Sliding, torsional, rolling friction of graspable parts: above 1 so a parallel grasp holds."""
GRIP_CONDIM = 4
"""Torsional friction on graspables, so a held object does not spin about the finger axis."""
PART_SITE_GROUP = 4
"""Rendering group of part and zone sites: not drawn by the default cameras."""

Vec = Sequence[float]
BOX = mujoco.mjtGeom.mjGEOM_BOX
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
ELLIPSOID = mujoco.mjtGeom.mjGEOM_ELLIPSOID


def yaw_quat(yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about z."""
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def axis_quat(axis: Vec, angle: float) -> list[float]:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about the unit vector ``axis``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    s = np.sin(angle / 2)
    return [float(np.cos(angle / 2)), *(float(v) for v in a * s)]


def planar(yaw: float, local_xy: Vec) -> np.ndarray:
    """``local_xy`` rotated by ``yaw``: an offset in the object's frame expressed in the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = local_xy[0], local_xy[1]
    return np.array([c * x - s * y, s * x + c * y])


def add_object(
    spec: mujoco.MjSpec, name: str, pos: Vec, yaw: float = 0.0, *, free: bool = True
) -> mujoco.MjsBody:
    """A root object body at ``pos`` rotated by ``yaw``; with a freejoint unless ``free=False``."""
    body = spec.worldbody.add_body(name=name, pos=list(pos), quat=yaw_quat(yaw))
    if free:
        body.add_freejoint(name=f"{name}/free")
    return body


def add_geom(
    body: mujoco.MjsBody,
    name: str,
    kind: mujoco.mjtGeom,
    size: Vec,
    pos: Vec = (0.0, 0.0, 0.0),
    rgba: Vec = (0.6, 0.6, 0.6, 1.0),
    *,
    mass: float | None = None,
    quat: Vec | None = None,
    fromto: Vec | None = None,
    grip: bool = False,
    friction: Vec | None = None,
) -> mujoco.MjsGeom:
    """A geom named ``name``; ``grip=True`` gives it the finger-friendly friction and condim."""
    geom = body.add_geom(name=name, type=kind, size=list(size), rgba=list(rgba))
    if fromto is not None:
        geom.fromto = list(fromto)
    else:
        geom.pos = list(pos)
    if quat is not None:
        geom.quat = list(quat)
    if mass is not None:
        geom.mass = mass
    if grip:
        geom.friction = list(GRIP_FRICTION)
        geom.condim = GRIP_CONDIM
    if friction is not None:
        geom.friction = list(friction)
    return geom


def add_part(body: mujoco.MjsBody, name: str, pos: Vec, size: float = 0.006) -> mujoco.MjsSite:
    """A named part site (``<object>/<part>``), invisible to the cameras."""
    return body.add_site(name=name, pos=list(pos), size=[size] * 3, group=PART_SITE_GROUP)


def add_open_box(
    body: mujoco.MjsBody,
    prefix: str,
    inner: Vec,
    depth: float,
    rgba: Vec,
    *,
    wall: float = 0.006,
    floor: float = 0.006,
    mass: float = 0.2,
) -> float:
    """Floor and four walls of an open container, bottom at the body origin.

    ``inner`` is the inner (length, width); returns the z of the floor's top face. Adds the site
    ``<prefix>/inside`` at the floor's top centre and the box site ``<prefix>/footprint`` that
    spans the inner volume (for "inside the container" predicates).
    """
    lx, ly = inner[0] / 2, inner[1] / 2
    parts = 5
    add_geom(
        body,
        f"{prefix}/floor",
        BOX,
        (lx + wall, ly + wall, floor / 2),
        (0, 0, floor / 2),
        rgba,
        mass=mass / parts,
    )
    hz = depth / 2
    z = floor + hz
    walls = {
        "wall_xp": ((wall / 2, ly + wall, hz), (lx + wall / 2, 0, z)),
        "wall_xn": ((wall / 2, ly + wall, hz), (-lx - wall / 2, 0, z)),
        "wall_yp": ((lx, wall / 2, hz), (0, ly + wall / 2, z)),
        "wall_yn": ((lx, wall / 2, hz), (0, -ly - wall / 2, z)),
    }
    for wall_name, (half, pos) in walls.items():
        add_geom(body, f"{prefix}/{wall_name}", BOX, half, pos, rgba, mass=mass / parts)
    add_part(body, f"{prefix}/inside", (0, 0, floor))
    body.add_site(
        name=f"{prefix}/footprint",
        type=BOX,
        pos=[0, 0, floor + depth / 2],
        size=[lx, ly, depth / 2],
        group=PART_SITE_GROUP,
    )
    return floor


def add_zone(
    spec: mujoco.MjSpec,
    name: str,
    center: Vec,
    half: Vec,
    rgba: Vec,
    yaw: float = 0.0,
) -> mujoco.MjsBody:
    """A visual-only coloured patch on the table with a box site ``name`` spanning the region.

    ``center`` is the patch centre on the table top, ``half`` the region's half extents
    (x, y, z); the site box covers ``[top, top + 2 * half_z]`` so predicates can test membership.
    """
    body = spec.worldbody.add_body(name=name, pos=list(center), quat=yaw_quat(yaw))
    geom = add_geom(body, f"{name}/patch", BOX, (half[0], half[1], 0.0008), (0, 0, 0.0008), rgba)
    geom.contype = 0
    geom.conaffinity = 0
    body.add_site(
        name=name,
        type=BOX,
        pos=[0, 0, half[2]],
        size=list(half),
        group=PART_SITE_GROUP,
    )
    return body
