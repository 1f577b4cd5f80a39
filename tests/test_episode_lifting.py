"""Lifting a reply to 3D: putting an object down brings its bottom, centred, onto the target;
inserting and sweeping with a held object use the surfaces around the masks, not the tops."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.episode.judge import judge_reply
from moka_rt.episode.lifting import DepthFrame, LiftingConfig, lift_affordance, support_height
from moka_rt.motion.affordance import Affordance3D
from moka_rt.sim.tasks.base import GroundTruthAffordance

W, H = 160, 120
F = 200.0
CAMERA_Z = 1.0
"""A camera looking straight down from 1 m onto a table at z = 0."""
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
T = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, CAMERA_Z], [0, 0, 0, 1]])


def _scene() -> tuple[DepthFrame, dict[str, np.ndarray]]:
    """A 4 cm tall block (pixels 30..50 x 50..70), a 1 cm tall tray and an 8 mm crumb on it."""
    depth = np.full((H, W), CAMERA_Z, dtype=np.float32)
    block = np.zeros((H, W), bool)
    block[50:70, 30:50] = True
    depth[block] = CAMERA_Z - 0.04
    tray = np.zeros((H, W), bool)
    tray[40:80, 100:140] = True
    depth[tray] = CAMERA_Z - 0.01
    crumb = np.zeros((H, W), bool)
    crumb[43:49, 129:135] = True
    depth[crumb] = CAMERA_Z - 0.018
    return DepthFrame(depth, K, T), {"block": block, "tray": tray, "crumb": crumb}


def _markset() -> msgs.MarkSet:
    marks = [
        msgs.Mark(label="P1", x=32, y=52, object="block"),
        msgs.Mark(label="P2", x=47, y=67, object="block"),
        msgs.Mark(label="Q1", x=120, y=60, object="tray"),
        msgs.Mark(label="Q2", x=131, y=45, object="crumb"),
    ]
    tiles = [
        msgs.Tile(name=f"{c}{r}", x0=i * 32, y0=(5 - r) * 24, x1=(i + 1) * 32, y1=(6 - r) * 24)
        for i, c in enumerate("abcde")
        for r in range(1, 6)
    ]
    return msgs.MarkSet(width=W, height=H, marks=marks, grid_rows=5, grid_cols=5, tiles=tiles)


def test_support_height_is_the_surface_around_the_mask():
    frame, masks = _scene()
    assert support_height(masks["block"], frame, 4) == pytest.approx(0.0, abs=1e-6)


def test_putting_down_moves_the_bottom_of_the_object_centred_onto_the_target():
    frame, masks = _scene()
    reply = msgs.MotionReply(
        grasp_keypoint="P1",
        function_keypoint="P1",
        target_keypoint="Q1",
        pre_contact_tile="d3",
        post_contact_tile="d3",
        pre_contact_height="above",
        target_angle="downward",
    )
    cfg = LiftingConfig()
    aff = lift_affordance(reply, _markset(), masks, frame, config=cfg)
    assert aff.grasp[2] == pytest.approx(0.04, abs=1e-6)
    # The function point is the block's bottom under the centre of its mask, not the marked corner.
    centre = (np.array([39.5, 59.5]) - K[:2, 2]) / F * (CAMERA_Z - 0.04) * np.array([1, -1])
    assert np.allclose(aff.function[:2], centre, atol=1e-6)
    assert aff.function[2] == pytest.approx(0.0, abs=1e-6)
    assert aff.target[2] == pytest.approx(0.01 + cfg.place_clearance, abs=1e-6)
    assert aff.pre_contact[2] == pytest.approx(aff.target[2] + cfg.above_offset, abs=1e-6)


def test_a_distinct_function_keypoint_is_kept():
    frame, masks = _scene()
    reply = msgs.MotionReply(
        grasp_keypoint="P1", function_keypoint="", target_keypoint="Q1", target_angle="downward"
    )
    aff = lift_affordance(reply, _markset(), masks, frame)
    assert aff.function is None
    assert aff.target[2] == pytest.approx(0.01, abs=1e-6)


def test_a_free_target_without_unattached_marks_is_no_mistake():
    markset = _markset()
    markset.marks = [m for m in markset.marks if m.label.startswith("P")]
    reply = msgs.MotionReply(grasp_keypoint="P1", target_angle="upward")
    lifted = Affordance3D(
        grasp=np.array([-0.04, 0.04, 0.04]),
        function=None,
        target=None,
        pre_contact=None,
        post_contact=None,
        target_angle="upward",
    )
    truth = GroundTruthAffordance(
        grasp=np.array([-0.04, 0.04, 0.04]),
        function=None,
        target=np.array([-0.04, 0.04, 0.14]),
        pre_contact=None,
        post_contact=None,
        target_angle="upward",
    )
    assert judge_reply(reply, lifted, truth, markset, K, T) == []
    markset.marks = _markset().marks
    assert judge_reply(reply, lifted, truth, markset, K, T)
    # Without the hierarchy every object is marked: another object's marks do not make the
    # free target a missing keypoint when the subtask names no unattached object.
    assert judge_reply(reply, lifted, truth, markset, K, T, unattached="") == []
    named = next(m.object for m in markset.marks if m.label.startswith("Q"))
    assert judge_reply(reply, lifted, truth, markset, K, T, unattached=named.upper())


def _tile_of(markset: msgs.MarkSet, point: np.ndarray) -> str:
    u, v = (K @ (np.linalg.inv(T) @ [*point, 1.0])[:3])[:2] / (CAMERA_Z - point[2])
    return next(t.name for t in markset.tiles if t.x0 <= u < t.x1 and t.y0 <= v < t.y1)


def test_without_a_target_the_pull_starts_at_the_held_point():
    """Pulling the held block: the pre-contact is the grasp point itself, not 8 cm before it."""
    frame, masks = _scene()
    markset = _markset()
    grasp = lift_affordance(msgs.MotionReply(grasp_keypoint="P1"), markset, masks, frame).grasp
    reply = msgs.MotionReply(
        grasp_keypoint="P1",
        pre_contact_tile=_tile_of(markset, grasp),
        post_contact_tile=_tile_of(markset, grasp + np.array([0.0, -0.2, 0.0])),
    )
    aff = lift_affordance(reply, markset, masks, frame)
    assert aff.target is None
    assert aff.pre_contact == pytest.approx(aff.grasp, abs=1e-9)
    assert aff.post_contact[2] == pytest.approx(aff.grasp[2], abs=1e-9)
    assert aff.post_contact[1] < aff.grasp[1] - 0.05


def test_a_tile_is_read_on_the_anchors_plane_not_on_the_surface_it_shows():
    """A waypoint beside a raised target keeps the target's xy when its tile is right: the
    table 4 cm below (what the tile shows) would move it outward along the camera ray."""
    frame, masks = _scene()
    markset = _markset()
    reply = msgs.MotionReply(
        target_keypoint="Q1", pre_contact_tile="d3", post_contact_tile="e3", target_angle="left"
    )
    cfg = LiftingConfig(approach_distance=0.0, follow_distance=0.0)
    aff = lift_affordance(reply, markset, masks, frame, config=cfg)
    assert aff.pre_contact == pytest.approx(aff.target, abs=1e-9)
    # The post-contact tile lies beyond the target: its point is on the target's plane.
    assert aff.post_contact[2] == pytest.approx(aff.target[2], abs=1e-9)
    u, v = (K @ (np.linalg.inv(T) @ [*aff.post_contact, 1.0])[:3])[:2] / (
        CAMERA_Z - aff.post_contact[2]
    )
    assert 128 <= u < 160 and 48 <= v < 72


def _world_xy(pixel: tuple[float, float], z: float) -> np.ndarray:
    return (np.array(pixel) - K[:2, 2]) / F * (CAMERA_Z - z) * np.array([1, -1])


def test_inserting_puts_the_hidden_lower_end_at_the_surface_the_object_stands_on():
    """Inserting the block's end (its own function mark): the mark lies on the block's top,
    4 cm above the end that goes in; the end is at the table around the block."""
    frame, masks = _scene()
    reply = msgs.MotionReply(
        grasp_keypoint="P1",
        function_keypoint="P2",
        target_keypoint="Q1",
        pre_contact_tile="d3",
        post_contact_tile="d3",
        pre_contact_height="above",
        target_angle="downward",
    )
    cfg = LiftingConfig()
    aff = lift_affordance(reply, _markset(), masks, frame, config=cfg)
    assert np.allclose(aff.function[:2], _world_xy((47, 67), 0.04), atol=1e-6)
    assert aff.function[2] == pytest.approx(0.0, abs=1e-6)
    assert aff.target[2] == pytest.approx(0.01 + cfg.place_clearance, abs=1e-6)


def test_sweeping_slides_the_tools_underside_on_the_surface_under_the_swept_thing():
    frame, masks = _scene()
    reply = msgs.MotionReply(
        grasp_keypoint="P1",
        function_keypoint="P2",
        target_keypoint="Q2",
        pre_contact_tile="d4",
        post_contact_tile="e4",
        target_angle="right",
    )
    aff = lift_affordance(reply, _markset(), masks, frame)
    assert aff.function[2] == pytest.approx(0.0, abs=1e-6)  # the block's underside, not its top
    assert aff.target[2] == pytest.approx(0.01, abs=1e-6)  # the tray under the crumb
    assert np.allclose(aff.target[:2], _world_xy((131, 45), 0.018), atol=1e-6)
    assert aff.pre_contact[2] == pytest.approx(0.01, abs=1e-6)
    assert aff.post_contact[2] == pytest.approx(0.01, abs=1e-6)
    # Coming down onto the target from above is no sweep: the marked heights are kept.
    above = msgspec.structs.replace(reply, pre_contact_height="above")
    aff = lift_affordance(above, _markset(), masks, frame)
    assert aff.function[2] == pytest.approx(0.04, abs=1e-6)
    assert aff.target[2] == pytest.approx(0.018, abs=1e-6)


def test_a_target_anywhere_on_a_containers_floor_is_no_mistake():
    """A put-down into a box: the ground truth's spot is one good place of many; a target
    over the floor region passes the judge, one beside the box does not."""
    markset = _markset()
    reply = msgs.MotionReply(grasp_keypoint="P1", target_keypoint="Q1", target_angle="downward")
    spot = np.array([0.03, 0.03, 0.02])
    truth = GroundTruthAffordance(
        grasp=np.array([-0.04, 0.04, 0.04]),
        function=None,
        target=spot,
        pre_contact=None,
        post_contact=None,
        target_angle="downward",
        target_region=(0.0, 0.0, np.pi / 4, 0.05, 0.02),
    )

    def lifted(target: np.ndarray) -> Affordance3D:
        return Affordance3D(
            grasp=np.array([-0.04, 0.04, 0.04]),
            function=None,
            target=target,
            pre_contact=None,
            post_contact=None,
            target_angle="downward",
        )

    far_on_the_floor = np.array([-0.03, -0.03, 0.02])  # 8.5 cm from the spot, along the yaw
    assert judge_reply(reply, lifted(far_on_the_floor), truth, markset, K, T) == []
    across = np.array([0.03, -0.03, 0.02])  # as far, but across the narrow side: off the floor
    (problem,) = judge_reply(reply, lifted(across), truth, markset, K, T)
    assert "target keypoint Q1" in problem


def _rod_and_case(case_angle: float) -> tuple[DepthFrame, dict[str, np.ndarray]]:
    """A 3 cm tall rod lying along the image x axis (world x) and an elongated 1 cm tall case
    whose long axis is turned ``case_angle`` (rad) from world x."""
    import cv2

    depth = np.full((H, W), CAMERA_Z, dtype=np.float32)
    rod = np.zeros((H, W), bool)
    rod[57:63, 20:60] = True
    depth[rod] = CAMERA_Z - 0.03
    case = np.zeros((H, W), np.uint8)
    box = cv2.boxPoints(((115.0, 60.0), (44.0, 18.0), -np.degrees(case_angle)))
    cv2.fillPoly(case, [np.round(box).astype(np.int32)], 1)
    depth[case > 0] = CAMERA_Z - 0.01
    return DepthFrame(depth, K, T), {"rod": rod, "case": case > 0}


def _put_into_case(held: str, masks: dict[str, np.ndarray], frame: DepthFrame) -> Affordance3D:
    """Lift "grasp ``held`` at P1 and put it down at Q1 on the case"."""
    marks = [
        msgs.Mark(label="P1", x=40, y=60, object=held),
        msgs.Mark(label="Q1", x=115, y=60, object="case"),
    ]
    markset = msgs.MarkSet(width=W, height=H, marks=marks, grid_rows=5, grid_cols=5, tiles=[])
    reply = msgs.MotionReply(
        grasp_keypoint="P1", function_keypoint="P1", target_keypoint="Q1", target_angle="downward"
    )
    return lift_affordance(reply, markset, masks, frame)


@pytest.mark.parametrize("case_angle", [0.0, 0.5, -1.2, np.pi / 2])
def test_putting_an_elongated_object_into_an_elongated_case_lines_their_axes_up(case_angle):
    frame, masks = _rod_and_case(case_angle)
    aff = _put_into_case("rod", masks, frame)
    # The case was drawn turned -case_angle in the image, whose rows run along world -y: its
    # world angle is case_angle; the turn is the smaller one (a rod is symmetric under a half turn).
    wanted = (case_angle + np.pi / 2) % np.pi - np.pi / 2
    assert abs(aff.place_turn) <= np.pi / 2 + 1e-9
    assert np.cos(2 * (aff.place_turn - wanted)) == pytest.approx(1.0, abs=0.01)


def test_a_round_object_is_not_turned():
    frame, masks = _rod_and_case(0.7)
    square = np.zeros((H, W), bool)
    square[50:70, 30:50] = True
    aff = _put_into_case("square", {**masks, "square": square}, frame)
    assert aff.place_turn == 0.0
