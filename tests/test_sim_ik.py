"""Differential IK through the world: pose tracking, speed limits, workspace clip."""

import mink
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from moka_rt.sim import panda, scene
from moka_rt.sim.ik import DifferentialIK
from moka_rt.sim.poses import quat_angle, top_down_quat
from moka_rt.sim.world import SimWorld


@pytest.fixture(scope="module")
def world():
    world = SimWorld(None, settle_s=0.0)
    yield world
    world.close()


def _track(world, position, quat, seconds, rate_hz=5.0):
    """Send the same pose target at ``rate_hz`` for ``seconds``; return the max |dq| seen."""
    peak = np.zeros(7)
    commanded = np.zeros(7)
    for _ in range(round(seconds * rate_hz)):
        world.set_pose_command(position, quat, 0.08, world.time)
        for _ in range(round(1 / (rate_hz * world.timestep))):
            world.step(world.timestep)
            peak = np.maximum(peak, np.abs(world.robot_state().dq))
            commanded = np.maximum(commanded, np.abs(world.controller.dq_target))
    return peak, commanded


@pytest.mark.parametrize(
    ("position", "yaw"),
    [((0.5, 0.1, 0.45), 0.3), ((0.7, -0.3, 0.42), -1.2), ((0.35, 0.3, 0.6), 1.0)],
)
def test_ik_tracks_a_pose_target_within_5mm_and_2deg(world, position, yaw):
    world.reset()
    quat = top_down_quat(yaw)
    _track(world, position, quat, seconds=2.5)
    state = world.robot_state()
    assert np.linalg.norm(state.ee_pos - position) < 0.005
    assert np.degrees(quat_angle(state.ee_quat, quat)) < 2.0
    assert not state.holding


def test_no_joint_exceeds_its_speed_limit_on_a_large_jump(world):
    world.reset()
    peak, commanded = _track(world, (0.7, -0.3, 0.42), top_down_quat(-1.2), seconds=2.0)
    assert np.all(commanded <= panda.VELOCITY_LIMITS + 1e-9)
    # The joints track the shaped targets: measured speeds stay within 5 % of the limits.
    assert np.all(peak <= panda.VELOCITY_LIMITS * 1.05)
    assert commanded.max() > 1.5  # the motion really was fast


@settings(max_examples=200, deadline=None)
@given(
    velocity=st.lists(st.floats(-50, 50), min_size=7, max_size=7),
    current=st.lists(st.floats(-2.6, 2.6), min_size=7, max_size=7),
)
def test_shaped_velocity_respects_speed_and_acceleration_limits(velocity, current):
    ik = _shared_ik()
    dt = 0.004
    current = np.clip(current, -ik.velocity_limits, ik.velocity_limits)
    shaped = ik.shape_velocity(np.array(velocity), current, dt)
    assert np.all(np.abs(shaped) <= ik.velocity_limits + 1e-12)
    assert np.all(np.abs(shaped - current) <= ik.acceleration_limits * dt + 1e-9)


@settings(max_examples=100, deadline=None)
@given(
    fraction=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
    target=st.tuples(st.floats(0.2, 0.8), st.floats(-0.4, 0.4), st.floats(0.42, 0.9)),
    yaw=st.floats(-3.1, 3.1),
)
def test_the_box_qp_gives_mink_solve_iks_velocity(fraction, target, yaw):
    """The QP handed to DAQP directly is mink.solve_ik's, limits included (near them too)."""
    ik = _shared_ik()
    low, high = panda.JOINT_LIMITS[:, 0], panda.JOINT_LIMITS[:, 1]
    q = low + np.array(fraction) * (high - low)
    ik.set_target(np.array(target), top_down_quat(yaw))
    ours = ik.solve(q, 0.01)
    ik.configuration.update(q)
    reference = mink.solve_ik(
        ik.configuration, list(ik.tasks), 0.01, "daqp", damping=ik.damping, limits=ik.limits
    )
    np.testing.assert_allclose(ours, reference, rtol=1e-9, atol=1e-9)


def test_the_world_runs_the_ik_at_100_hz_by_default(world):
    assert world.ik_period_s == pytest.approx(0.01)


_IK: list[DifferentialIK] = []


def _shared_ik() -> DifferentialIK:
    if not _IK:
        _IK.append(DifferentialIK(scene.ROBOT_BASE))
    return _IK[0]


def test_targets_below_the_table_are_clipped_to_the_workspace(world, caplog):
    world.reset()
    low = world.controller.workspace.low
    with caplog.at_level("WARNING", logger="moka_rt.sim.control"):
        _track(world, (0.5, 0.0, scene.TABLE_TOP_Z - 0.1), top_down_quat(0.0), seconds=2.5)
    state = world.robot_state()
    assert state.ee_pos[2] == pytest.approx(low[2], abs=0.003)
    assert np.linalg.norm(state.ee_pos[:2] - [0.5, 0.0]) < 0.005
    assert any("outside the workspace box" in record.message for record in caplog.records)
    assert sum("outside the workspace box" in r.message for r in caplog.records) == 1


def test_twist_command_moves_the_fingertip_at_the_commanded_velocity(world):
    world.reset()
    _track(world, (0.5, 0.0, 0.6), top_down_quat(0.0), seconds=2.0)
    start = world.robot_state().ee_pos
    for _ in range(10):
        world.set_twist_command([0.0, 0.1, 0.0], [0.0, 0.0, 0.0], 0.08, world.time)
        world.step(0.1)
    moved = world.robot_state().ee_pos - start
    assert moved[1] == pytest.approx(0.1, abs=0.01)
    assert abs(moved[0]) < 0.005 and abs(moved[2]) < 0.005
