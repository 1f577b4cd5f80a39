"""The planned path: the rigidly held function point visits pre-contact, target and
post-contact, the tool axis turns to ``target_angle``, phases come in order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moka_rt.grasping import Grasp
from moka_rt.motion import (
    Affordance3D,
    InvalidAffordanceError,
    PathConfig,
    PathPlanningError,
    Phase,
    path_from_waypoints,
    plan_neutral_path,
    plan_path,
    safe_height_from_depth,
)
from moka_rt.motion.pose import rotate_z, top_down_quaternion, yaw_from_quaternion
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance
from tests.test_grasping_scenes import Box, K, render, top_camera

SAFE_Z = 0.25
GRASP = Grasp(position=np.array([0.5, 0.1, 0.01]), yaw=0.3, width=0.02)


def _sweep(angle: str = "forward", release: bool = True) -> Affordance3D:
    """A broom held by its handle, head 20 cm away along +y and 1 cm lower."""
    return Affordance3D(
        grasp=np.array([0.5, 0.1, 0.02]),
        function=np.array([0.5, 0.3, 0.0]),
        target=np.array([0.65, -0.05, 0.01]),
        pre_contact=np.array([0.55, -0.05, 0.01]),
        post_contact=np.array([0.75, -0.05, 0.02]),
        target_angle=angle,
        release=release,
    )


def _attached(poses, grasp_world: np.ndarray, function_world: np.ndarray):
    """Function point at each pose, rigidly attached at the close pose."""
    close = next(p for p in poses if p.phase == "close")
    offset_hand = rotate_z(function_world - grasp_world, -close.yaw)
    return {p.phase: p.position + rotate_z(offset_hand, p.yaw) for p in poses}, offset_hand


def test_function_point_passes_through_the_waypoints():
    aff = _sweep()
    poses = plan_path(aff, GRASP, safe_z=SAFE_Z)
    function_at, _ = _attached(poses, GRASP.position, aff.function)
    for name in ("pre_contact", "target", "post_contact"):
        assert np.linalg.norm(function_at[name] - getattr(aff, name)) < 1e-3


@pytest.mark.parametrize(
    ("angle", "direction"),
    [("left", (0, 1)), ("right", (0, -1)), ("forward", (1, 0)), ("backward", (-1, 0))],
)
def test_target_angle_turns_the_grasp_to_function_axis(angle, direction):
    aff = _sweep(angle)
    cfg = PathConfig(yaw_limits=(-3.2, 3.2))  # wide enough for every direction from yaw 0.3
    poses = plan_path(aff, GRASP, safe_z=SAFE_Z, config=cfg)
    _, offset_hand = _attached(poses, GRASP.position, aff.function)
    for pose in poses:
        if pose.phase in ("transport", "pre_contact", "target", "post_contact"):
            axis = rotate_z(offset_hand, pose.yaw)[:2]
            assert np.allclose(axis / np.linalg.norm(axis), direction, atol=1e-6)
    assert all(-3.2 <= p.yaw <= 3.2 for p in poses)
    close = next(p for p in poses if p.phase == "close")
    assert math.remainder(close.yaw - GRASP.yaw, math.pi) == pytest.approx(0.0, abs=1e-9)


def test_phases_and_gripper_in_order():
    poses = plan_path(_sweep(), GRASP, safe_z=SAFE_Z)
    assert [p.phase for p in poses] == [
        "pre_grasp",
        "descend",
        "close",
        "lift",
        "transport",
        "pre_contact",
        "target",
        "post_contact",
        "release",
        "retreat",
    ]
    assert all(isinstance(p.phase, Phase) for p in poses)
    cfg = PathConfig()
    grippers = [p.gripper for p in poses]
    opening = min(cfg.open_width, GRASP.width + 2 * cfg.grasp_margin)
    assert grippers[:2] == [opening] * 2
    assert grippers[2:8] == [cfg.closed_width] * 6
    assert grippers[8:] == [min(cfg.open_width, GRASP.width + cfg.release_margin)] * 2
    assert np.allclose(poses[1].position, GRASP.position)
    assert poses[0].position[2] >= SAFE_Z and poses[-1].position[2] >= SAFE_Z


def test_jaws_open_only_as_wide_as_the_grasp_needs():
    thin = Grasp(GRASP.position, GRASP.yaw, width=0.009)
    poses = plan_path(_sweep(), thin, safe_z=SAFE_Z)
    by_phase = {p.phase: p for p in poses}
    cfg = PathConfig()
    assert by_phase["descend"].gripper == pytest.approx(0.009 + 2 * cfg.grasp_margin)
    assert by_phase["release"].gripper == pytest.approx(0.009 + cfg.release_margin)
    wide = Grasp(GRASP.position, GRASP.yaw, width=0.07)
    assert plan_path(_sweep(), wide, safe_z=SAFE_Z)[0].gripper == cfg.open_width
    assert by_phase["lift"].max_speed == cfg.lift_speed


def test_carried_tool_clears_the_safe_height():
    aff = _sweep()
    poses = plan_path(aff, GRASP, safe_z=SAFE_Z)
    function_at, _ = _attached(poses, GRASP.position, aff.function)
    for name in ("lift", "transport"):
        assert function_at[name][2] >= SAFE_Z - 1e-9
        assert dict((p.phase, p) for p in poses)[name].position[2] >= SAFE_Z


def test_nothing_grasped_moves_the_closed_fingertip_through_the_waypoints():
    aff = Affordance3D(
        grasp=None,
        function=None,
        target=np.array([0.6, 0.0, 0.05]),
        pre_contact=np.array([0.7, 0.0, 0.05]),
        post_contact=np.array([0.55, 0.0, 0.05]),
        target_angle="backward",
    )
    poses = plan_path(aff, None, safe_z=SAFE_Z, start_yaw=0.4)
    assert [p.phase for p in poses] == [
        "transport",
        "pre_contact",
        "target",
        "post_contact",
        "retreat",
    ]
    by_phase = {p.phase: p for p in poses}
    for name in ("pre_contact", "target", "post_contact"):
        assert np.linalg.norm(by_phase[name].position - getattr(aff, name)) < 1e-9
    assert all(p.gripper == PathConfig().closed_width for p in poses)
    assert all(p.yaw == pytest.approx(0.4) for p in poses)


def test_upward_keeps_the_grasp_yaw():
    poses = plan_path(_sweep("upward"), GRASP, safe_z=SAFE_Z, start_yaw=GRASP.yaw)
    assert {round(p.yaw, 9) for p in poses} == {round(GRASP.yaw, 9)}


def test_yaw_limit_binds_and_the_turn_stops_at_it():
    # Axis at grasp time points to +y (90 deg); "right" (-90 deg) needs a half turn.
    cfg = PathConfig(yaw_limits=(-1.6, 1.7))
    grasp = Grasp(position=np.array([0.5, 0.1, 0.01]), yaw=1.5, width=0.02)
    poses = plan_path(_sweep("right"), grasp, safe_z=SAFE_Z, start_yaw=1.5, config=cfg)
    assert all(-1.6 - 1e-9 <= p.yaw <= 1.7 + 1e-9 for p in poses)
    carry = next(p for p in poses if p.phase == "target").yaw
    close = next(p for p in poses if p.phase == "close").yaw
    # The grasp yaw 1.5 (1.5 - pi is outside) must turn by pi; it stops at the limit -1.6.
    assert close == pytest.approx(1.5) and carry == pytest.approx(-1.6)


def test_release_false_keeps_holding_while_retreating():
    poses = plan_path(_sweep(release=False), GRASP, safe_z=SAFE_Z)
    assert "release" not in [p.phase for p in poses]
    assert poses[-1].phase == "retreat"
    assert poses[-1].gripper == PathConfig().closed_width


def test_floor_stops_the_fingertip_above_the_table():
    aff = Affordance3D(None, None, np.array([0.6, 0.0, -0.01]), None, None)
    poses = plan_path(aff, None, safe_z=SAFE_Z, config=PathConfig(floor_z=0.005))
    assert min(p.position[2] for p in poses) == pytest.approx(0.005)


def test_inconsistent_requests_are_rejected():
    with pytest.raises(PathPlanningError, match="no grasp was given"):
        plan_path(_sweep(), None, safe_z=SAFE_Z)
    with pytest.raises(PathPlanningError, match="nothing to do"):
        plan_path(Affordance3D(None, None, None, None, None), None, safe_z=SAFE_Z)
    with pytest.raises(InvalidAffordanceError, match="target_angle 'sideways'"):
        Affordance3D(None, None, np.zeros(3), None, None, target_angle="sideways")
    with pytest.raises(InvalidAffordanceError, match="3 finite numbers"):
        Affordance3D(np.array([0.1, 0.2]), None, None, None, None)


def test_ground_truth_converts_and_gives_its_known_grasp():
    truth = GroundTruthAffordance(
        grasp=np.array([0.5, 0.0, 0.03]),
        function=None,
        target=np.array([0.6, 0.2, 0.05]),
        pre_contact=np.array([0.6, 0.2, 0.15]),
        post_contact=None,
        target_angle="downward",
        grasp_yaw=0.7,
        release=True,
    )
    aff = Affordance3D.from_ground_truth(truth)
    assert aff.target_angle == "downward" and aff.release and aff.grasp_yaw == 0.7
    assert [name for name, _ in aff.waypoints()] == ["pre_contact", "target"]
    grasp = aff.known_grasp()
    assert grasp.yaw == 0.7 and np.allclose(grasp.position, truth.grasp)
    poses = plan_path(aff, grasp, safe_z=SAFE_Z)
    by_phase = {p.phase: p for p in poses}
    assert np.allclose(by_phase["target"].position, truth.target)  # function = grasp point
    with pytest.raises(InvalidAffordanceError, match="grasp_yaw"):
        Affordance3D(np.zeros(3), None, None, None, None).known_grasp()


def test_safe_height_is_above_the_highest_surface():
    T = top_camera(z=1.0)
    depth, _ = render([Box(0.5, 0.0, 0.05, 0.03, 0.12), Box(0.4, 0.1, 0.03, 0.03, 0.04)], T)
    depth[10, 10] = 0.2  # one flying pixel 80 cm above the table
    depth[20, 20] = np.nan
    assert safe_height_from_depth(depth, K, T, margin=0.05) == pytest.approx(0.17, abs=1e-4)


def test_neutral_path_lifts_before_leaving():
    poses = plan_neutral_path(
        np.array([0.6, 0.1, 0.05]), 0.3, np.array([0.3, 0.0, 0.5]), 0.0, safe_z=0.3, gripper=0.0
    )
    assert [p.phase for p in poses] == ["retreat", "neutral"]
    assert np.allclose(poses[0].position, [0.6, 0.1, 0.3])
    high = plan_neutral_path(
        np.array([0.6, 0.1, 0.4]), 0.3, np.array([0.3, 0.0, 0.5]), 0.0, safe_z=0.3, gripper=0.0
    )
    assert [p.phase for p in high] == ["neutral"]


def test_top_down_quaternion_round_trips_yaw():
    for yaw in (-3.0, -1.0, 0.0, 0.5, 2.9):
        q = top_down_quaternion(yaw)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert yaw_from_quaternion(q) == pytest.approx(yaw)


def test_scripted_waypoints_become_path_poses():
    waypoints = [
        EEWaypoint(pos=np.array([0.5, 0.0, 0.3]), yaw=0.1, gripper=0.08),
        EEWaypoint(np.array([0.5, 0.0, 0.1]), 0.1, 0.0, settle_s=0.5, max_speed=0.1),
    ]
    poses = path_from_waypoints(waypoints)
    assert [p.phase for p in poses] == ["scripted", "scripted"]
    assert np.allclose(poses[1].position, [0.5, 0.0, 0.1])
    assert (poses[1].settle_s, poses[1].max_speed, poses[1].gripper) == (0.5, 0.1, 0.0)


def test_a_pull_from_where_the_object_is_drags_without_lifting():
    """Unplugging: the first waypoint is the held point itself, so the hand moves straight on
    from the grasp at the grasp's height, unturned, through the waypoints."""
    grasp = Grasp(position=np.array([0.5, -0.05, 0.013]), yaw=1.5, width=0.022)
    keypoint = np.array([0.502, -0.051, 0.028])
    aff = Affordance3D(
        grasp=keypoint,
        function=None,
        target=None,
        pre_contact=keypoint,
        post_contact=keypoint + np.array([0.0, -0.12, 0.0]),
        target_angle="right",
    )
    poses = plan_path(aff, grasp, safe_z=SAFE_Z, start_yaw=0.0)
    assert [p.phase for p in poses] == [
        "pre_grasp",
        "descend",
        "close",
        "pre_contact",
        "post_contact",
        "release",
        "retreat",
    ]
    by_phase = {p.phase: p for p in poses}
    close = by_phase["close"]
    assert all(p.yaw == pytest.approx(close.yaw) for p in poses)
    assert by_phase["pre_contact"].position == pytest.approx(close.position, abs=1e-9)
    assert by_phase["post_contact"].position == pytest.approx(
        close.position + np.array([0.0, -0.12, 0.0]), abs=1e-9
    )


def test_a_waypoint_away_from_the_object_still_lifts_first():
    grasp = Grasp(position=np.array([0.5, -0.05, 0.013]), yaw=1.5, width=0.022)
    keypoint = np.array([0.5, -0.05, 0.028])
    aff = Affordance3D(
        grasp=keypoint,
        function=None,
        target=None,
        pre_contact=keypoint + np.array([0.1, 0.0, 0.0]),
        post_contact=keypoint + np.array([0.1, -0.12, 0.0]),
        target_angle="right",
    )
    phases = [p.phase for p in plan_path(aff, grasp, safe_z=SAFE_Z)]
    assert phases[3:5] == ["lift", "transport"]


def test_place_turn_turns_the_held_object_and_lands_its_centre_on_the_target():
    put_down = Affordance3D(
        grasp=np.array([0.5, 0.1, 0.03]),
        function=np.array([0.52, 0.1, 0.0]),
        target=np.array([0.4, -0.2, 0.02]),
        pre_contact=np.array([0.4, -0.2, 0.14]),
        post_contact=None,
        target_angle="downward",
        place_turn=0.6,
    )
    poses = plan_path(put_down, GRASP, safe_z=SAFE_Z, start_yaw=GRASP.yaw)
    close = next(p for p in poses if p.phase == "close").yaw
    carry = next(p for p in poses if p.phase == "target").yaw
    assert carry - close == pytest.approx(0.6)
    points, _ = _attached(poses, GRASP.position, put_down.function)
    assert np.allclose(points["target"], put_down.target, atol=1e-9)
    unturned = plan_path(
        Affordance3D(**{**put_down.__dict__, "place_turn": 0.0}), GRASP, safe_z=SAFE_Z
    )
    assert {round(p.yaw, 9) for p in unturned} == {round(GRASP.yaw, 9)}


def test_place_turn_must_be_an_angle():
    with pytest.raises(InvalidAffordanceError, match="place_turn"):
        Affordance3D(None, None, np.zeros(3), None, None, place_turn=float("nan"))
