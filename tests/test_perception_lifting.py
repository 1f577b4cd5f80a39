"""Lifting pixels to 3D with a synthetic pinhole camera at arbitrary poses: project/deproject
round trips, the OpenCV axis convention, depth holes, and waypoints inside their tile."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from moka_rt.perception import (
    DepthMissingError,
    LiftingError,
    TileGrid,
    deproject,
    project,
    waypoint_from_tile,
)

W, H = 640, 480
K = np.array([[525.0, 0.0, 319.5], [0.0, 530.0, 241.0], [0.0, 0.0, 1.0]])


def pose(rotation_vector: tuple[float, float, float], position: tuple[float, ...]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array(rotation_vector, dtype=np.float64))[0]
    T[:3, 3] = position
    return T


def top_down(height: float = 1.2, tilt: float = 0.15) -> np.ndarray:
    """Camera above the table looking down (camera z = world -z), slightly tilted."""
    T = pose((np.pi, 0.0, 0.0), (0.4, -0.1, height))
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([tilt, 0.05, 0.0]))[0]
    return T


def plane_depth(T: np.ndarray, plane_z: float) -> np.ndarray:
    """Depth image of the horizontal plane z = plane_z."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    world_dz = rays @ T[2, :3]
    return (plane_z - T[2, 3]) / world_dz


@pytest.mark.parametrize("seed", range(5))
def test_deproject_then_project_is_the_identity(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = pose(tuple(rng.uniform(-np.pi, np.pi, 3)), tuple(rng.uniform(-2, 2, 3)))
    depth = rng.uniform(0.3, 3.0, size=(H, W))
    pixels = rng.integers([0, 0], [W, H], size=(50, 2))
    world = np.array([deproject(p, depth, K, T) for p in pixels])
    np.testing.assert_allclose(project(world, K, T), pixels, atol=1e-9)
    camera = (world - T[:3, 3]) @ T[:3, :3]
    np.testing.assert_allclose(camera[:, 2], depth[pixels[:, 1], pixels[:, 0]])


def test_opencv_axes_x_right_y_down_z_forward() -> None:
    T = pose((0.3, -0.2, 0.9), (1.0, 2.0, 3.0))
    depth = np.full((H, W), 2.0)
    R, t = T[:3, :3], T[:3, 3]
    centre = deproject((319.5 + 0.5, 241), depth, K, T)  # 0.5 px right of the principal point
    np.testing.assert_allclose(centre, t + R @ [0.5 / 525 * 2, 0, 2])
    right = deproject((600, 241), depth, K, T) - t
    down = deproject((319, 470), depth, K, T) - t
    assert (R.T @ right)[0] > 0.5 and (R.T @ down)[1] > 0.5


def test_project_single_point_and_points_behind() -> None:
    T = np.eye(4)
    np.testing.assert_allclose(project(np.array([0.0, 0.0, 1.0]), K, T), [319.5, 241.0])
    with pytest.raises(LiftingError, match="1 of 2 points are not in front"):
        project(np.array([[0, 0, 1.0], [0, 0, -1.0]]), K, T)


@pytest.mark.parametrize("hole", [0.0, np.nan, np.inf, -np.inf])
def test_depth_hole_takes_the_nearest_depth_on_the_mask(hole: float) -> None:
    T = top_down()
    depth = np.full((H, W), 1.2)
    mask = np.zeros((H, W), dtype=bool)
    mask[200:260, 300:360] = True
    depth[mask] = 1.0
    depth[220:240, 320:340] = hole
    depth[215:245, 345:360] = 1.05  # closer to (330, 230) than the rest of the mask
    point = deproject((330, 230), depth, K, T, mask=mask)
    camera_z = ((point - T[:3, 3]) @ T[:3, :3])[2]
    assert camera_z == pytest.approx(1.0)
    np.testing.assert_allclose(project(point, K, T), [330, 230], atol=1e-9)


def test_depth_hole_without_mask_searches_the_neighbourhood() -> None:
    T = top_down()
    depth = np.full((H, W), 1.1)
    depth[100:140, 100:140] = 0.0
    depth[119, 140] = 0.9  # the nearest valid pixel, 15 px away
    point = deproject((125, 119), depth, K, T, search_radius=25)
    assert ((point - T[:3, 3]) @ T[:3, :3])[2] == pytest.approx(0.9)
    with pytest.raises(DepthMissingError, match=r"within 5 px of \(120, 120\)"):
        deproject((120, 120), depth, K, T, search_radius=5)


def test_mask_without_valid_depth_raises() -> None:
    depth = np.full((H, W), np.nan)
    mask = np.zeros((H, W), dtype=bool)
    mask[10:20, 10:20] = True
    with pytest.raises(DepthMissingError, match="on the mask"):
        deproject((15, 15), depth, K, np.eye(4), mask=mask)


def test_bad_arguments_raise() -> None:
    depth = np.ones((H, W))
    with pytest.raises(LiftingError, match="outside the 640x480"):
        deproject((W, 0), depth, K, np.eye(4))
    with pytest.raises(LiftingError, match="3x3"):
        deproject((0, 0), depth, np.eye(4), np.eye(4))
    with pytest.raises(LiftingError, match="4x4"):
        deproject((0, 0), depth, K, np.eye(3))


@pytest.mark.parametrize("tile", ["a1", "c3", "e5", "b4"])
def test_tile_waypoints_lie_in_their_tile(tile: str) -> None:
    grid, T, table_z = TileGrid(W, H), top_down(), 0.02
    depth = plane_depth(T, table_z)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = grid.box(tile)
    for _ in range(20):
        point = waypoint_from_tile(tile, grid, "same", 0.1, 0.05, depth, K, T, rng)
        assert point[2] == pytest.approx(0.1)
        u, v = project(np.array([point[0], point[1], table_z]), K, T)
        assert x0 - 1e-6 <= u <= x1 - 1 + 1e-6 and y0 - 1e-6 <= v <= y1 - 1 + 1e-6


def test_above_adds_the_offset_and_sampling_is_seeded() -> None:
    grid, T = TileGrid(W, H), top_down()
    depth = plane_depth(T, 0.0)
    same = waypoint_from_tile("d2", grid, "same", 0.1, 0.08, depth, K, T, np.random.default_rng(1))
    above = waypoint_from_tile(
        "d2", grid, "above", 0.1, 0.08, depth, K, T, np.random.default_rng(1)
    )
    np.testing.assert_allclose(above[:2], same[:2])
    assert above[2] == pytest.approx(0.18)
    other = waypoint_from_tile("d2", grid, "same", 0.1, 0.08, depth, K, T, np.random.default_rng(2))
    assert not np.allclose(other, same)


def test_tile_waypoint_bridges_holes_within_the_tile() -> None:
    grid, T = TileGrid(W, H), top_down()
    depth = plane_depth(T, 0.0)
    x0, y0, x1, y1 = grid.box("c3")
    depth[y0:y1, x0 : x1 - 3] = 0.0
    point = waypoint_from_tile("c3", grid, "same", 0.0, 0.0, depth, K, T, np.random.default_rng(0))
    assert grid.tile_at(*(round(c) for c in project(point, K, T))) == "c3"
    depth[y0:y1, x0:x1] = np.nan
    with pytest.raises(DepthMissingError, match="tile 'c3'"):
        waypoint_from_tile("c3", grid, "same", 0.0, 0.0, depth, K, T, np.random.default_rng(0))


def test_invalid_height_mode_raises() -> None:
    grid, T = TileGrid(W, H), top_down()
    with pytest.raises(LiftingError, match=r"one of \('same', 'above'\), got 'below'"):
        waypoint_from_tile("c3", grid, "below", 0.0, 0.0, np.ones((H, W)), K, T, None)
