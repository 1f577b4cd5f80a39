"""Synthetic top-down depth images for the grasping tests and benchmark, and tests of them.

A pinhole camera above a table plane with boxes and lying cylinders, ray-cast analytically (no
renderer needed). ``test_grasping_antipodal.py`` and ``benchmarks/bench_grasping.py`` import the
scene helpers from here; the tests below check the renderer itself against closed-form depths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WIDTH, HEIGHT = 640, 480
K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])


def top_camera(x: float = 0.5, y: float = 0.0, z: float = 1.0, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world pose of a camera at ``(x, y, z)`` looking straight down, turned by
    ``roll`` about world z (at roll 0 image right = world -y, image down = world -x)."""
    c, s = math.cos(roll), math.sin(roll)
    down = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = rz @ down
    T[:3, 3] = (x, y, z)
    return T


@dataclass(frozen=True)
class Box:
    """A box resting on the table: centre (x, y), half sizes (a along its yaw, b across), height."""

    x: float
    y: float
    a: float
    b: float
    h: float
    yaw: float = 0.0

    def local_xy(self, xy: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = xy - np.array([self.x, self.y])
        return np.stack((d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c), -1)

    def hit(self, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit (inf for a miss); rays in world frame (N, 3)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        o = rot @ (origin - np.array([self.x, self.y, 0.0]))
        d = rays @ rot.T
        lo = np.array([-self.a, -self.b, 0.0])
        hi = np.array([self.a, self.b, self.h])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o) / d
            t2 = (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        return np.where((tmax >= tmin) & (tmax > 0), tmin, np.inf)


@dataclass(frozen=True)
class LyingCylinder:
    """A cylinder lying on the table: centre (x, y), radius r, half length, axis yaw."""

    x: float
    y: float
    r: float
    half_length: float
    yaw: float = 0.0

    def local_xy(self, xy: np.ndarray) -> np.ndarray:
        return Box(self.x, self.y, self.half_length, self.r, 2 * self.r, self.yaw).local_xy(xy)

    def hit(self, origin: np.ndarray, rays: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        o = rot @ (origin - np.array([self.x, self.y, self.r]))
        d = rays @ rot.T
        # Axis along local x: solve (oy + t dy)^2 + (oz + t dz)^2 = r^2.
        qa = d[:, 1] ** 2 + d[:, 2] ** 2
        qb = 2 * (o[1] * d[:, 1] + o[2] * d[:, 2])
        qc = o[1] ** 2 + o[2] ** 2 - self.r**2
        disc = qb**2 - 4 * qa * qc
        t = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2 * qa)
        along = o[0] + t * d[:, 0]
        return np.where((disc >= 0) & (np.abs(along) <= self.half_length), t, np.inf)


def render(objects, T: np.ndarray, table_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth image (metres, float32) and label image (0 table, k for object k-1)."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    cam = np.stack(((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)), -1)
    rays = cam.reshape(-1, 3) @ T[:3, :3].T
    origin = T[:3, 3]
    best = (table_z - origin[2]) / rays[:, 2]
    label = np.zeros(best.shape, np.int32)
    for k, obj in enumerate(objects, start=1):
        t = obj.hit(origin, rays)
        closer = t < best
        best = np.where(closer, t, best)
        label[closer] = k
    # Depth along the camera's z is the ray parameter, since camera rays have z = 1.
    return best.reshape(HEIGHT, WIDTH).astype(np.float32), label.reshape(HEIGHT, WIDTH)


def bounding_box(label: np.ndarray, k: int) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(label == k)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def test_table_depth_is_camera_height():
    depth, label = render([], top_camera(z=1.0))
    assert np.allclose(depth, 1.0, atol=1e-6)
    assert not label.any()


def test_box_top_and_cylinder_crest_depths():
    T = top_camera(z=1.0)
    box = Box(0.5, 0.0, 0.03, 0.02, 0.05)
    depth, label = render([box], T)
    assert label[239, 319] == 1
    assert abs(depth[239, 319] - 0.95) < 1e-6
    cylinder = LyingCylinder(0.5, 0.0, 0.02, 0.1, yaw=0.4)
    depth, label = render([cylinder], T)
    assert abs(depth[239, 319] - 0.96) < 1e-4


def test_world_points_of_rendered_pixels_lie_on_the_box():
    T = top_camera(z=1.0, roll=0.6)
    box = Box(0.45, 0.05, 0.04, 0.015, 0.03, yaw=0.8)
    depth, label = render([box], T)
    ys, xs = np.nonzero(label == 1)
    cam = np.stack(((xs - K[0, 2]) / K[0, 0], (ys - K[1, 2]) / K[1, 1], np.ones(xs.size)), 1)
    world = (cam * depth[ys, xs, None]) @ T[:3, :3].T + T[:3, 3]
    local = box.local_xy(world[:, :2])
    assert np.all((world[:, 2] > -1e-5) & (world[:, 2] < 0.03 + 1e-5))
    assert np.median(world[:, 2]) > 0.03 - 1e-5  # mostly the top face, some side wall
    assert np.all(np.abs(local[:, 0]) <= box.a + 1e-5)
    assert np.all(np.abs(local[:, 1]) <= box.b + 1e-5)
