"""SimWorld: watchdog, determinism, neutral pose out of view, reset, truth, grasping."""

from typing import ClassVar

import mujoco
import numpy as np
import pytest

from moka_rt.sim import panda
from moka_rt.sim.errors import UnknownTaskError
from moka_rt.sim.poses import top_down_quat
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Subtask, Task
from moka_rt.sim.world import SimWorld


class LiftBoxTask(Task):
    """A 5 cm, 100 g box in front of the robot, and a mug as a distractor."""

    name = "test_lift_box"
    instruction = "Lift the box."
    subtasks = (Subtask("lift the box", "box", "", "up"),)
    aliases: ClassVar[dict[str, tuple[str, ...]]] = {"box": ("cube",)}

    def build(self, spec, table, rng):
        x = 0.5 + rng.uniform(-0.05, 0.05)
        box = spec.worldbody.add_body(name="box", pos=[x, 0.0, table.top_z + 0.025])
        box.add_freejoint()
        box.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025] * 3, mass=0.1, rgba=[0.8, 0.2, 0.2, 1]
        )
        box.add_site(name="box/top", pos=[0, 0, 0.025])
        mug = spec.worldbody.add_body(name="mug", pos=[0.4, 0.2, table.top_z + 0.04])
        mug.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.035, 0.04, 0])

    def check(self, model, data, index):
        return bool(data.body("box").xpos[2] > 0.4 + 0.1)

    def ground_truth(self, model, data, index):
        centre = data.body("box").xpos.copy()
        return GroundTruthAffordance(
            grasp=centre,
            function=None,
            target=None,
            pre_contact=None,
            post_contact=None,
            target_angle="upward",
        )

    def scripted_solution(self, model, data, index):
        centre = data.body("box").xpos.copy()
        return [
            EEWaypoint(centre + np.array([0, 0, 0.12]), 0.0, 0.08),
            EEWaypoint(centre, 0.0, 0.08, settle_s=0.2),
            EEWaypoint(centre, 0.0, 0.0, settle_s=1.0),
        ]


def _far_pose_command(world):
    world.set_pose_command([0.65, -0.25, 0.5], top_down_quat(0.5), 0.08, world.time)


def test_watchdog_holds_the_arm_when_commands_stop():
    world = SimWorld(None, watchdog_s=0.5, settle_s=0.0)
    _far_pose_command(world)
    world.step(0.45)
    moving = world.robot_state()
    assert not moving.holding
    assert np.abs(moving.dq).max() > 1.0  # still on its way to the far target
    world.step(0.07)
    stale = world.robot_state()
    assert stale.holding
    world.step(0.3)  # a controlled stop at the acceleration limits
    stopped = world.robot_state()
    assert np.linalg.norm(stopped.ee_pos - stale.ee_pos) < 0.06
    assert np.abs(stopped.dq).max() < 0.05
    world.step(2.0)
    held = world.robot_state()
    assert held.holding
    assert np.linalg.norm(held.ee_pos - stopped.ee_pos) < 0.005
    assert np.linalg.norm(held.ee_pos - [0.65, -0.25, 0.5]) > 0.1


def test_fresh_commands_are_not_held():
    world = SimWorld(None, settle_s=0.0)
    assert world.robot_state().holding  # no command yet
    _far_pose_command(world)
    world.step(0.1)
    assert not world.robot_state().holding


def test_lockstep_runs_are_bitwise_identical():
    runs = []
    for _ in range(2):
        world = SimWorld(LiftBoxTask(), seed=3)
        for tick in range(10):
            world.set_pose_command(
                [0.5, 0.05 * tick / 10, 0.6],
                top_down_quat(0.1 * tick),
                0.08 - tick * 0.005,
                world.time,
            )
            world.step(0.2)
        runs.append(world.data.qpos.copy())
    assert np.array_equal(runs[0], runs[1])


class LatchingLiftBoxTask(LiftBoxTask):
    """LiftBoxTask that watches every physics step (so the world steps one at a time)."""

    def on_step(self, model, data):
        self.steps = getattr(self, "steps", 0) + 1


def test_stepping_between_ik_ticks_in_one_call_gives_the_same_physics():
    """Without an on_step hook the world hands MuJoCo whole runs of steps between IK ticks;
    with one it steps one at a time. Both, and chunks that end between IK ticks, give bitwise
    the same state."""
    latching = LatchingLiftBoxTask()
    runs = []
    for task, chunk in ((LiftBoxTask(), 0.2), (latching, 0.2), (LiftBoxTask(), 0.004)):
        world = SimWorld(task, seed=1)
        for tick in range(5):
            world.set_pose_command([0.5, 0.03 * tick, 0.6], top_down_quat(0.0), 0.05, world.time)
            for _ in range(round(0.2 / chunk)):
                world.step(chunk)
        runs.append((world.data.qpos.copy(), world.data.qvel.copy(), world.time))
    for qpos, qvel, time in runs[1:]:
        assert np.array_equal(qpos, runs[0][0]) and np.array_equal(qvel, runs[0][1])
        assert time == runs[0][2]
    assert latching.steps == round((0.3 + 1.0) / 0.002)  # settling, then 5 x 0.2 s


def test_seed_changes_the_layout_and_reset_restores_it():
    world = SimWorld(LiftBoxTask(), seed=0)
    start = world.truth().objects["box"].pos
    world.reset(seed=1)
    assert not np.allclose(world.truth().objects["box"].pos, start)
    world.reset(seed=0)
    assert np.allclose(world.truth().objects["box"].pos, start)
    _far_pose_command(world)
    world.step(1.0)
    world.reset()
    assert world.time == 0.0
    assert np.allclose(world.robot_state().q, panda.NEUTRAL_Q)


def test_neutral_pose_leaves_the_table_free_in_the_top_camera():
    world = SimWorld(None, settle_s=0.0)
    _, geoms = world.render_with_segmentation("top")
    model = world.model
    robot = model.body_rootid[model.geom_bodyid] == model.body(panda.BASE_BODY).id
    robot_pixels = np.isin(geoms, np.flatnonzero(robot))
    table_pixels = geoms == model.geom("table_top").id
    rows, cols = np.nonzero(table_pixels)
    # Inside the bounding box of the visible table top, not one pixel shows the robot.
    assert rows.size > 0.5 * geoms.size
    region = np.zeros_like(robot_pixels)
    region[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] = True
    assert not np.any(robot_pixels & region)


def test_go_neutral_drives_back_from_the_table():
    world = SimWorld(None, settle_s=0.0)
    for _ in range(10):
        world.set_pose_command([0.5, 0.1, 0.5], top_down_quat(0.0), 0.08, world.time)
        world.step(0.2)
    before = world.time
    assert world.go_neutral()
    assert world.time - before > 0.5  # it moved there, it did not jump
    assert np.abs(world.robot_state().q - panda.NEUTRAL_Q).max() < 0.01


def test_truth_lists_objects_and_parts():
    world = SimWorld(LiftBoxTask())
    truth = world.truth()
    assert set(truth.objects) == {"box", "mug"}
    assert truth.parts["box/top"][2] == pytest.approx(0.45, abs=0.002)
    assert truth.objects["box"].pos[2] == pytest.approx(0.425, abs=0.002)


def test_unknown_task_name_lists_the_registry():
    with pytest.raises(UnknownTaskError, match="not_a_task"):
        SimWorld("not_a_task")


def test_gripper_picks_a_100g_box_lifts_10cm_and_holds_2s():
    world = SimWorld(LiftBoxTask())
    assert world.run_scripted(world.scripted_solution(0))
    start = world.truth().objects["box"].pos
    lift = start + np.array([0, 0, 0.10])
    assert world.run_scripted([EEWaypoint(lift, 0.0, 0.0, settle_s=0.5)])
    lifted = world.truth().objects["box"].pos
    assert lifted[2] - start[2] == pytest.approx(0.10, abs=0.01)
    for _ in range(10):
        world.set_pose_command(lift, top_down_quat(0.0), 0.0, world.time)
        world.step(0.2)
    held = world.truth().objects["box"].pos
    assert np.linalg.norm(held - lifted) < 0.005
    assert world.check(0)
    assert 0.045 < world.robot_state().gripper_width < 0.051
