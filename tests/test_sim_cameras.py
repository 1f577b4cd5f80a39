"""Cameras: calibration conventions, deprojection from depth, segmentation by name."""

from typing import ClassVar

import cv2
import mujoco
import numpy as np
import pytest

from moka_rt.sim.cameras import deproject
from moka_rt.sim.errors import RenderSizeError, UnknownCameraError, UnknownObjectError
from moka_rt.sim.tasks.base import Subtask, Task
from moka_rt.sim.world import SimWorld

BLOCK_TOP = 0.4 + 0.06


class BlocksTask(Task):
    """A tall block, a flat puck and one block hidden under the table."""

    name = "test_blocks"
    instruction = "Look at the blocks."
    subtasks = (Subtask("look", "", "block", ""),)
    aliases: ClassVar[dict[str, tuple[str, ...]]] = {"block": ("brick", "red block")}

    def build(self, spec, table, rng):
        block = spec.worldbody.add_body(name="block", pos=[0.55, 0.12, table.top_z + 0.03])
        block.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.04, 0.03, 0.03])
        puck = spec.worldbody.add_body(name="puck", pos=[0.4, -0.2, table.top_z + 0.01])
        puck.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.04, 0.01, 0])
        hidden = spec.worldbody.add_body(name="hidden", pos=[0.5, 0.0, 0.1])
        hidden.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.02])

    def check(self, model, data, index):
        return True

    def ground_truth(self, model, data, index):
        raise NotImplementedError

    def scripted_solution(self, model, data, index):
        return []


@pytest.fixture(scope="module")
def world():
    world = SimWorld(BlocksTask(), settle_s=0.0)
    yield world
    world.close()


def test_top_camera_extrinsics_follow_the_opencv_convention(world):
    image = world.render("top")
    rotation = image.extrinsics[:3, :3]
    assert np.allclose(rotation[:, 2], [0, 0, -1], atol=1e-9)  # z forward = looking down
    assert np.allclose(rotation[:, 1], [-1, 0, 0], atol=1e-9)  # y down the image = towards robot
    assert np.allclose(rotation[:, 0], [0, -1, 0], atol=1e-9)  # x right = world -y
    assert image.rgb.shape == (480, 640, 3) and image.rgb.dtype == np.uint8
    assert image.depth.shape == (480, 640) and image.depth.dtype == np.float32
    assert image.intrinsics[0, 2] == pytest.approx(319.5)


def test_depth_pixels_deproject_onto_the_object_within_5mm(world):
    image = world.render("top")
    masks = world.segment("top", ["block"])
    rows, cols = np.nonzero(masks["block"])
    centre = world.truth().objects["block"].pos
    inside = cv2.erode(masks["block"].astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    for v, u in zip(rows[::25], cols[::25], strict=True):
        point = deproject(u, v, float(image.depth[v, u]), image.intrinsics, image.extrinsics)
        # Every block pixel lands on the block (top face or, near the rim, a side face) ...
        assert abs(point[0] - centre[0]) < 0.04 + 0.005
        assert abs(point[1] - centre[1]) < 0.03 + 0.005
        assert 0.4 - 0.005 < point[2] < BLOCK_TOP + 0.005
        # ... and pixels well inside the mask on its top face.
        if inside[v, u]:
            assert point[2] == pytest.approx(BLOCK_TOP, abs=0.005)
    # The pixel that the block's top centre projects to deprojects back onto it.
    top_centre = np.array([centre[0], centre[1], BLOCK_TOP, 1.0])
    camera_point = np.linalg.inv(image.extrinsics) @ top_centre
    u, v = (image.intrinsics @ (camera_point[:3] / camera_point[2]))[:2]
    u, v = round(u), round(v)
    point = deproject(u, v, float(image.depth[v, u]), image.intrinsics, image.extrinsics)
    assert np.linalg.norm(point - top_centre[:3]) < 0.005


def test_segmentation_by_name_and_alias(world):
    masks = world.segment("top", ["block", "Red Block", "puck"])
    assert masks["block"].sum() > 500
    assert np.array_equal(masks["block"], masks["Red Block"])
    assert not np.any(masks["block"] & masks["puck"])
    assert set(world.visible_objects("top")) == {"block", "puck"}


def test_unknown_or_hidden_object_error_lists_the_visible_objects(world):
    with pytest.raises(UnknownObjectError, match=r"unknown.*visible objects: \['block', 'puck'\]"):
        world.segment("top", ["teapot"])
    with pytest.raises(UnknownObjectError, match="'hidden' is not visible"):
        world.segment("top", ["hidden"])


def test_other_cameras_and_sizes(world):
    assert world.render("front").rgb.shape == (480, 640, 3)
    small = world.render("wrist", 320, 240)
    assert small.rgb.shape == (240, 320, 3)
    assert small.intrinsics[1, 2] == pytest.approx(119.5)
    with pytest.raises(RenderSizeError, match="offscreen buffer 640x480"):
        world.render("top", 1280, 960)
    with pytest.raises(UnknownCameraError, match="cameras: \\['top', 'front', 'wrist'\\]"):
        world.render("side")
