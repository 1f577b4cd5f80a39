"""Antipodal grasp sampling on synthetic top-down depth images: every grasp's jaws land on the
object's opposite sides, its width matches the object's, and failures say why."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moka_rt.grasping import (
    AntipodalConfig,
    AntipodalGraspSampler,
    Grasp,
    GraspingError,
    GraspSelectionError,
    InvalidGraspInputError,
    NoGraspFoundError,
    closing_axis,
    select_grasp,
)
from moka_rt.grasping.camera import pixels_to_world
from tests.test_grasping_scenes import Box, K, LyingCylinder, bounding_box, render, top_camera

SAMPLER = AntipodalGraspSampler()


def _boundary(label: np.ndarray, k: int) -> np.ndarray:
    """Object pixels within 2 pixels of a pixel that is not the object."""
    inside = label == k
    eroded = inside.copy()
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            eroded &= np.roll(np.roll(inside, dy, 0), dx, 1)
    return inside & ~eroded


def _chord(half_a: float, half_b: float, centre: np.ndarray, axis: np.ndarray) -> float:
    """Length of the line through ``centre`` along ``axis`` inside the rectangle |x|<=a, |y|<=b
    (object-local coordinates)."""
    with np.errstate(divide="ignore"):
        t1 = (np.array([-half_a, -half_b]) - centre) / axis
        t2 = (np.array([half_a, half_b]) - centre) / axis
    return float(np.min(np.maximum(t1, t2)) - np.max(np.minimum(t1, t2)))


def _check_jaws_on_opposite_sides(obj, grasps, depth, label, T, width_tol):
    """Contacts on the object's rim, on opposite sides of its centre line, width ~ the chord."""
    rim = _boundary(label, 1)
    half = (obj.a, obj.b) if isinstance(obj, Box) else (obj.half_length, obj.r)
    rotation = np.array(
        [[math.cos(obj.yaw), math.sin(obj.yaw)], [-math.sin(obj.yaw), math.cos(obj.yaw)]]
    )
    for g in grasps:
        (ua, va), (ub, vb) = g.contacts
        assert rim[va, ua] and rim[vb, ub], f"contact off the object's rim: {g}"
        pts = pixels_to_world(
            np.array([ua, ub], float), np.array([va, vb], float), depth[[va, vb], [ua, ub]], K, T
        )
        local = obj.local_xy(pts[:, :2])
        axis = rotation @ closing_axis(g.yaw)
        across = int(np.argmax(np.abs(axis)))  # the object axis the jaws squeeze along
        assert local[0, across] * local[1, across] < 0, f"contacts on one side: {local}"
        assert np.all(np.abs(local[:, across]) > 0.5 * half[across])
        chord = _chord(*half, obj.local_xy(g.position[:2]), axis)
        assert abs(g.width - chord) < width_tol, f"width {g.width:.4f} vs chord {chord:.4f}"


def _scene(obj, roll: float = 0.0):
    T = top_camera(roll=roll)
    depth, label = render([obj], T)
    return depth, label, T


@pytest.mark.parametrize("roll", [0.0, 0.7])
def test_box_grasps_squeeze_its_opposite_faces(roll):
    obj = Box(0.5, 0.0, 0.05, 0.02, 0.05, yaw=0.3)
    depth, label, T = _scene(obj, roll)
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1), rng=1)
    assert len(grasps) >= 10
    _check_jaws_on_opposite_sides(obj, grasps, depth, label, T, width_tol=0.005)
    for g in grasps:
        assert g.position[2] == pytest.approx(0.05 - SAMPLER.config.depth_offset, abs=1e-3)
        assert 0.0 <= g.score <= 1.0


def test_lying_cylinder_grasped_across_its_diameter():
    obj = LyingCylinder(0.52, 0.06, 0.02, 0.1, yaw=1.0)
    depth, label, T = _scene(obj)
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1), rng=2)
    assert len(grasps) >= 10
    _check_jaws_on_opposite_sides(obj, grasps, depth, label, T, width_tol=0.008)
    for g in grasps:
        turn = math.remainder(g.yaw - obj.yaw, math.pi)  # jaws close across the axis
        assert abs(turn) < math.atan(SAMPLER.config.friction_coef) + 0.05


def test_thin_handle_gets_grasps_above_the_table():
    handle = Box(0.45, -0.05, 0.15, 0.01, 0.02, yaw=-0.5)
    depth, label, T = _scene(handle)
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1), rng=3)
    assert len(grasps) == SAMPLER.config.num_grasps
    _check_jaws_on_opposite_sides(handle, grasps, depth, label, T, width_tol=0.004)
    for g in grasps:
        assert SAMPLER.config.table_clearance - 1e-3 <= g.position[2] <= 0.02
    spread = np.ptp([handle.local_xy(g.position[:2])[0] for g in grasps])
    assert spread > 0.15, "grasps should spread along the handle"


def test_object_touching_the_box_and_the_image_border():
    tight = Box(0.5, 0.02, 0.04, 0.015, 0.03, yaw=0.2)
    depth, label, T = _scene(tight)
    sampler = AntipodalGraspSampler(AntipodalConfig(box_margin_px=0))
    grasps = sampler.sample(depth, K, T, bounding_box(label, 1), rng=4)
    _check_jaws_on_opposite_sides(tight, grasps, depth, label, T, width_tol=0.005)
    # A bar running out of the image at its left edge (image left = world +y).
    cut = Box(0.5, 0.47, 0.12, 0.012, 0.025, yaw=math.pi / 2)
    depth, label, T = _scene(cut)
    box = bounding_box(label, 1)
    assert box[0] == 0
    grasps = SAMPLER.sample(depth, K, T, box, rng=4)
    assert len(grasps) >= 5
    _check_jaws_on_opposite_sides(cut, grasps, depth, label, T, width_tol=0.004)


def test_same_seed_same_grasps_other_seed_other_grasps():
    obj = Box(0.5, 0.0, 0.06, 0.02, 0.04, yaw=0.9)
    depth, label, T = _scene(obj)
    box = bounding_box(label, 1)

    def key(grasps):
        return [(tuple(g.position), g.yaw, g.width, g.contacts) for g in grasps]

    first = key(SAMPLER.sample(depth, K, T, box, rng=7))
    assert first == key(SAMPLER.sample(depth, K, T, box, rng=np.random.default_rng(7)))
    assert first != key(SAMPLER.sample(depth, K, T, box, rng=8))


def test_grasps_are_spread_by_suppression():
    obj = Box(0.5, 0.0, 0.08, 0.015, 0.03, yaw=0.0)
    depth, label, T = _scene(obj)
    cfg = SAMPLER.config
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1))
    for i, a in enumerate(grasps):
        for b in grasps[i + 1 :]:
            near = np.linalg.norm(a.position[:2] - b.position[:2]) < cfg.nms_distance
            turn = abs(math.remainder(a.yaw - b.yaw, math.pi))
            assert not (near and turn < cfg.nms_angle)
    assert [g.score for g in grasps] == sorted((g.score for g in grasps), reverse=True)


def test_object_wider_than_the_gripper_has_no_grasp():
    obj = Box(0.5, 0.0, 0.06, 0.06, 0.04)
    depth, label, T = _scene(obj)
    with pytest.raises(NoGraspFoundError, match="does not fit the gripper") as info:
        SAMPLER.sample(depth, K, T, bounding_box(label, 1))
    assert isinstance(info.value, GraspingError)
    assert "12." in info.value.reason  # the narrowest width found, 12 cm


def test_empty_box_has_no_edges():
    depth, _, T = _scene(Box(0.5, 0.0, 0.02, 0.02, 0.03))
    with pytest.raises(NoGraspFoundError, match="no depth edges"):
        SAMPLER.sample(depth, K, T, (20, 20, 80, 80))


def test_mask_keeps_grasps_on_the_segmented_object():
    target = Box(0.5, 0.0, 0.04, 0.015, 0.03)
    neighbour = Box(0.5, -0.045, 0.04, 0.012, 0.05)
    T = top_camera()
    depth, label = render([target, neighbour], T)
    x0, y0, x1, y1 = bounding_box(label, 1)
    box = (x0, y0, x1 + 30, y1)  # a loose box that also covers the neighbour
    grasps = SAMPLER.sample(depth, K, T, box, mask=label == 1)
    _check_jaws_on_opposite_sides(target, grasps, depth, label, T, width_tol=0.005)


def test_missing_depth_readings_are_tolerated():
    obj = Box(0.5, 0.0, 0.05, 0.02, 0.05, yaw=0.3)
    depth, label, T = _scene(obj)
    holes = np.random.default_rng(0).random(depth.shape) < 0.01
    depth = np.where(holes & (label == 0), np.nan, depth).astype(np.float32)
    depth[holes & (label == 0) & (np.arange(depth.shape[1]) % 2 == 0)] = 0.0
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1), table_z=0.0)
    assert grasps
    assert all(np.isfinite(g.position).all() for g in grasps)


def test_bad_inputs_are_rejected_with_what_was_expected():
    depth, _, T = _scene(Box(0.5, 0.0, 0.02, 0.02, 0.03))
    with pytest.raises(InvalidGraspInputError, match="inside the 640x480 image"):
        SAMPLER.sample(depth, K, T, (600, 10, 700, 50))
    with pytest.raises(InvalidGraspInputError, match="3x3"):
        SAMPLER.sample(depth, np.eye(4), T, (10, 10, 50, 50))
    with pytest.raises(InvalidGraspInputError, match="max_width"):
        AntipodalConfig(max_width=0.004)


def _grasp(x: float, y: float) -> Grasp:
    return Grasp(position=np.array([x, y, 0.02]), yaw=0.0, width=0.03)


def test_select_grasp_nearest_within_distance():
    grasps = [_grasp(0.5, 0.0), _grasp(0.52, 0.01), _grasp(0.6, 0.1)]
    # Horizontal distance: the keypoint sits on the top surface, above the grasp centres.
    assert select_grasp(grasps, np.array([0.521, 0.012, 0.08]), 0.01) is grasps[1]
    with pytest.raises(GraspSelectionError, match=r"nearest of 3 is 5\.0 cm away"):
        select_grasp(grasps, np.array([0.5, -0.05, 0.0]), max_distance=0.03)
    with pytest.raises(GraspSelectionError, match="no grasps"):
        select_grasp([], np.zeros(3))


def test_jaws_do_not_land_on_a_taller_neighbour():
    bar = Box(0.5, 0.0, 0.1, 0.01, 0.02)  # along world x, 2 cm wide
    wall = Box(0.45, 0.025, 0.05, 0.005, 0.08)  # 1 cm beside it, along its x < 0.5 half
    T = top_camera()
    depth, label = render([bar, wall], T)
    grasps = SAMPLER.sample(depth, K, T, bounding_box(label, 1), mask=label == 1)
    assert len(grasps) >= 5
    _check_jaws_on_opposite_sides(bar, grasps, depth, label, T, width_tol=0.004)
    reach = SAMPLER.config.finger_width / 2
    assert min(g.position[0] for g in grasps) > 0.5 + reach - 0.003


def test_select_grasp_prefers_the_best_scored_close_to_the_nearest():
    slanted = Grasp(position=np.array([0.50, 0.0, 0.02]), yaw=0.4, width=0.01, score=0.4)
    square = Grasp(position=np.array([0.51, 0.0, 0.02]), yaw=0.0, width=0.01, score=0.9)
    far = Grasp(position=np.array([0.55, 0.0, 0.02]), yaw=0.0, width=0.01, score=1.0)
    keypoint = np.array([0.499, 0.0, 0.03])
    grasps = [slanted, square, far]
    assert select_grasp(grasps, keypoint) is slanted
    assert select_grasp(grasps, keypoint, prefer_within=0.015) is square
    # Never past max_distance, however well scored.
    assert select_grasp(grasps, keypoint, max_distance=0.005, prefer_within=0.1) is slanted
