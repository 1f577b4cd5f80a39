"""Geometric queries on simulator state that the success predicates are made of."""

from __future__ import annotations

import mujoco
import numpy as np

from moka_rt.sim.tasks.base import TableFrame

RESTING_SPEED = 0.05
"""A free object moving slower than this (m/s, linear) counts as resting."""


def site_pos(data: mujoco.MjData, name: str) -> np.ndarray:
    """World position of site ``name`` (a copy)."""
    return data.site(name).xpos.copy()


def body_pos(data: mujoco.MjData, name: str) -> np.ndarray:
    """World position of body ``name``'s origin (a copy)."""
    return data.body(name).xpos.copy()


def body_axis(data: mujoco.MjData, name: str, axis: int = 0) -> np.ndarray:
    """World direction of body ``name``'s local axis ``axis`` (0 x, 1 y, 2 z)."""
    return data.body(name).xmat.reshape(3, 3)[:, axis].copy()


def body_yaw(data: mujoco.MjData, name: str) -> float:
    """Heading of body ``name``'s local x axis about world z (rad)."""
    x = body_axis(data, name, 0)
    return float(np.arctan2(x[1], x[0]))


def in_site_box(
    model: mujoco.MjModel, data: mujoco.MjData, site: str, point: np.ndarray, margin: float = 0.0
) -> bool:
    """Whether ``point`` lies in the box site ``site`` (its half sizes grown by ``margin``)."""
    s = data.site(site)
    local = s.xmat.reshape(3, 3).T @ (np.asarray(point) - s.xpos)
    half = model.site(site).size + margin
    return bool(np.all(np.abs(local) <= half))


def in_site_footprint(
    model: mujoco.MjModel, data: mujoco.MjData, site: str, point: np.ndarray, margin: float = 0.0
) -> bool:
    """Whether ``point``'s projection on the box site's local xy plane lies inside its footprint."""
    s = data.site(site)
    local = s.xmat.reshape(3, 3).T @ (np.asarray(point) - s.xpos)
    half = model.site(site).size[:2] + margin
    return bool(np.all(np.abs(local[:2]) <= half))


def joint_q(data: mujoco.MjData, name: str) -> float:
    """Position of the 1-dof joint ``name``."""
    return float(data.joint(name).qpos[0])


def speed(data: mujoco.MjData, body: str) -> float:
    """Linear speed (m/s) of the free object ``body`` (its freejoint ``<body>/free``)."""
    return float(np.linalg.norm(data.joint(f"{body}/free").qvel[:3]))


def is_resting(data: mujoco.MjData, body: str, max_speed: float = RESTING_SPEED) -> bool:
    """Whether the free object ``body`` moves slower than ``max_speed``."""
    return speed(data, body) < max_speed


def height_above(data: mujoco.MjData, body: str, table: TableFrame) -> float:
    """Height of body ``body``'s origin above the table top (m)."""
    return float(data.body(body).xpos[2] - table.top_z)


def touching_robot(model: mujoco.MjModel, data: mujoco.MjData, body: str, own: set[int]) -> bool:
    """Whether ``body``'s subtree touches a moving body outside the task's bodies ``own``.

    The task's own bodies (``own``: body ids) and static bodies (the table, welded to the
    world) are excluded, which leaves the robot: the gripper's fingers when the object is held.
    """
    root = model.body(body).id
    for i in range(data.ncon):
        c = data.contact[i]
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        for mine, other in ((b1, b2), (b2, b1)):
            if model.body_rootid[mine] != root:
                continue
            if model.body_weldid[other] != 0 and model.body_rootid[other] not in own:
                return True
    return False


def robot_contact_points(
    model: mujoco.MjModel, data: mujoco.MjData, body: str, own: set[int]
) -> list[np.ndarray]:
    """World points where ``body``'s subtree touches a moving body outside ``own`` (the robot)."""
    root = model.body(body).id
    points = []
    for i in range(data.ncon):
        c = data.contact[i]
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        for mine, other in ((b1, b2), (b2, b1)):
            if model.body_rootid[mine] != root:
                continue
            if model.body_weldid[other] != 0 and model.body_rootid[other] not in own:
                points.append(c.pos.copy())
    return points
