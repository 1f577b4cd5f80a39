"""The affordance picture: chosen points, tiles and the motion arrows, and clear errors for
labels or tiles that were not drawn."""

from __future__ import annotations

import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.perception import MarkError, TileGrid, TileNameError, draw_affordance, draw_marks
from moka_rt.perception.affordance import GRASP_COLOR, PATH_COLOR, TARGET_COLOR

W, H = 640, 480
GRID = TileGrid(W, H)
REPLY = msgs.MotionReply(
    grasp_keypoint="P1",
    function_keypoint="P2",
    target_keypoint="Q1",
    pre_contact_tile="b2",
    post_contact_tile="d4",
    pre_contact_height="same",
    post_contact_height="above",
    target_angle="forward",
)


def annotated() -> tuple[np.ndarray, msgs.MarkSet]:
    rgb = np.full((H, W, 3), 100, dtype=np.uint8)
    grasped = ("broom", np.array([[150, 300], [220, 330]]))
    unattached = ("trash", np.array([[350, 250], [400, 260]]))
    return draw_marks(rgb, grasped, unattached, GRID)


def near(image: np.ndarray, x: float, y: float, color: tuple[int, int, int], r: int = 20) -> int:
    patch = image[int(y) - r : int(y) + r, int(x) - r : int(x) + r].astype(int)
    return int(np.all(np.abs(patch - np.array(color)) < 30, axis=2).sum())


def test_points_and_motion_are_drawn() -> None:
    image, markset = annotated()
    picture = draw_affordance(image, markset, REPLY, caption="sweep the trash")
    assert picture.shape == image.shape and picture.dtype == np.uint8
    assert near(picture, 150, 300, GRASP_COLOR) > 10
    assert near(picture, 350, 250, TARGET_COLOR) > 10
    pre = GRID.centre("b2")
    middle = ((pre[0] + 350) / 2, (pre[1] + 250) / 2)
    assert near(picture, *middle, PATH_COLOR, r=6) > 5, "arrow pre-contact -> target"
    post = GRID.centre("d4")
    middle = ((post[0] + 350) / 2, (post[1] + 250) / 2)
    assert near(picture, *middle, PATH_COLOR, r=6) > 5, "arrow target -> post-contact"
    assert not np.array_equal(picture[:40, :300], image[:40, :300]), "caption"


def test_sampled_waypoints_replace_tile_centres() -> None:
    image, markset = annotated()
    picture = draw_affordance(image, markset, REPLY, waypoint_pixels={"pre_contact": (100, 420)})
    middle = ((100 + 350) / 2, (420 + 250) / 2)
    assert near(picture, *middle, PATH_COLOR, r=6) > 5


def test_without_target_or_tiles_nothing_breaks() -> None:
    image, markset = annotated()
    reply = msgs.MotionReply(grasp_keypoint="P1", function_keypoint="P1")
    picture = draw_affordance(image, markset, reply)
    assert near(picture, 150, 300, GRASP_COLOR) > 10


def test_unknown_labels_and_tiles_raise() -> None:
    image, markset = annotated()
    with pytest.raises(MarkError, match=r"no mark 'P9' was drawn; marks drawn: P1, P2, Q1, Q2"):
        draw_affordance(image, markset, msgs.MotionReply(grasp_keypoint="P9"))
    with pytest.raises(TileNameError, match=r"no tile 'f7'.*a1\.\.e5"):
        draw_affordance(image, markset, msgs.MotionReply(pre_contact_tile="f7"))
    with pytest.raises(MarkError, match="marks were drawn on 640x480"):
        draw_affordance(image[:100], markset, REPLY)
