"""Marks on the image: dots and labels where the metadata says, labels that never overlap even on
crowded points, sizes that follow the image size, and a lossless PNG round trip."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from moka_rt.perception import (
    MarkError,
    PerceptionError,
    TileGrid,
    decode_png,
    draw_marks,
    encode_png,
    layout_marks,
)
from moka_rt.perception.drawing import Style
from moka_rt.perception.marks import GRASPED_COLOR, UNATTACHED_COLOR

W, H = 640, 480
GRID = TileGrid(W, H)
P_POINTS = np.array([[200, 240], [120, 200], [300, 260], [210, 150], [180, 330], [260, 200]])
Q_POINTS = np.array([[480, 300], [430, 250], [530, 350], [520, 250], [440, 360], [560, 300]])


def scene(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)


def boxes_overlap(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_markset_lists_every_mark_and_tile() -> None:
    _, markset = draw_marks(scene(), ("broom", P_POINTS), ("trash", Q_POINTS), GRID)
    assert [m.label for m in markset.marks] == [f"P{i}" for i in range(1, 7)] + [
        f"Q{i}" for i in range(1, 7)
    ]
    assert [(m.x, m.y) for m in markset.marks] == [tuple(p) for p in P_POINTS] + [
        tuple(q) for q in Q_POINTS
    ]
    assert {m.object for m in markset.marks[:6]} == {"broom"}
    assert {m.object for m in markset.marks[6:]} == {"trash"}
    assert (markset.width, markset.height, markset.grid_rows, markset.grid_cols) == (W, H, 5, 5)
    assert [t.name for t in markset.tiles] == list(GRID.names)


def test_dots_and_labels_are_drawn_where_the_metadata_says() -> None:
    rgb = np.full((H, W, 3), 128, dtype=np.uint8)
    image, markset = draw_marks(rgb, ("broom", P_POINTS), ("trash", Q_POINTS), GRID)
    layout = layout_marks(GRID, ("broom", P_POINTS), ("trash", Q_POINTS))
    assert [p.mark for p in layout.placed] == markset.marks
    for placed in layout.placed:
        color = np.array(placed.color)
        assert np.array_equal(image[placed.mark.y, placed.mark.x], color)
        x0, y0, x1, y1 = placed.label_box
        inside = image[y0:y1, x0:x1].astype(int)
        text_pixels = np.all(np.abs(inside - color) < 40, axis=2).sum()
        assert text_pixels > 20, f"label {placed.mark.label} is drawn in its box"
    unmarked = draw_marks(rgb, None, None, GRID)[0]
    assert np.array_equal(unmarked[5:300, 20:100], image[5:300, 20:100]), "nothing else drawn"


def test_grid_lines_and_tile_names_are_drawn() -> None:
    rgb = np.full((H, W, 3), 128, dtype=np.uint8)
    image, markset = draw_marks(rgb, None, None, GRID)
    assert markset.marks == []
    assert not np.array_equal(image[:, 128], rgb[:, 128]), "column line"
    assert not np.array_equal(image[96, :], rgb[96, :]), "row line"
    assert np.array_equal(image[50, 60], rgb[50, 60]), "tile interiors stay untouched"
    a5 = image[2:14, 2:14].astype(int)
    assert (a5.sum(axis=2) > 600).any() and (a5.sum(axis=2) < 100).any(), "outlined tile name"


def crowded(n: int, centre: tuple[int, int], spread: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array(centre) + rng.integers(-spread, spread + 1, size=(n, 2))


@pytest.mark.parametrize("seed", range(8))
def test_labels_never_overlap_on_crowded_points(seed: int) -> None:
    grasped = ("a", crowded(8, (300, 240), 25, seed))
    unattached = ("b", crowded(8, (330, 250), 25, seed + 100))
    layout = layout_marks(GRID, grasped, unattached)
    boxes = [p.label_box for p in layout.placed]
    for a, b in itertools.combinations(boxes, 2):
        assert not boxes_overlap(a, b), (a, b)
    for x0, y0, x1, y1 in boxes:
        assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H


def test_labels_avoid_the_dots_when_there_is_room() -> None:
    points = np.array([[100 + 40 * i, 100 + 25 * (i % 2)] for i in range(6)])
    layout = layout_marks(GRID, ("a", points), ("b", points + np.array([0, 200])))
    r = layout.style.dot_radius
    for placed in layout.placed:
        for other in layout.placed:
            dot = (other.mark.x - r, other.mark.y - r, other.mark.x + r + 1, other.mark.y + r + 1)
            assert not boxes_overlap(placed.label_box, dot)
        assert not placed.leader


@pytest.mark.parametrize("corner", [(0, 0), (W - 1, 0), (0, H - 1), (W - 1, H - 1)])
def test_labels_stay_inside_the_image_at_corners(corner: tuple[int, int]) -> None:
    layout = layout_marks(GRID, ("a", np.array([corner, corner])), None)
    for placed in layout.placed:
        x0, y0, x1, y1 = placed.label_box
        assert x0 >= 0 and y0 >= 0 and x1 <= W and y1 <= H


def test_sizes_scale_with_the_image() -> None:
    small, large = Style.for_image(640, 480), Style.for_image(1280, 960)
    assert large.dot_radius == 2 * small.dot_radius
    assert large.label_scale == pytest.approx(2 * small.label_scale)
    big_grid = TileGrid(1280, 960)
    layout = layout_marks(big_grid, ("a", P_POINTS * 2), None)
    w = layout.placed[0].label_box[2] - layout.placed[0].label_box[0]
    w_small = layout_marks(GRID, ("a", P_POINTS), None).placed[0].label_box
    assert w > 1.6 * (w_small[2] - w_small[0])


def test_colours_red_for_grasped_blue_for_unattached() -> None:
    layout = layout_marks(GRID, ("a", P_POINTS[:1]), ("b", Q_POINTS[:1]))
    assert [p.color for p in layout.placed] == [GRASPED_COLOR, UNATTACHED_COLOR]
    assert GRASPED_COLOR == (255, 0, 0) and UNATTACHED_COLOR == (0, 0, 255)


def test_bad_inputs_raise() -> None:
    with pytest.raises(MarkError, match="outside the 640x480 image"):
        draw_marks(scene(), ("a", np.array([[640, 10]])), None, GRID)
    with pytest.raises(MarkError, match="must be"):
        draw_marks(scene()[:100], None, None, GRID)
    with pytest.raises(MarkError, match=r"\(n, 2\)"):
        draw_marks(scene(), ("a", np.array([1, 2, 3])), None, GRID)


def test_png_round_trip_is_lossless_and_keeps_rgb_order() -> None:
    image, _ = draw_marks(scene(1), ("a", P_POINTS), ("b", Q_POINTS), GRID)
    data = encode_png(image)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(decode_png(data), image)
    red = np.zeros((4, 4, 3), dtype=np.uint8)
    red[..., 0] = 255
    bgr = cv2.imdecode(np.frombuffer(encode_png(red), np.uint8), cv2.IMREAD_COLOR)
    assert bgr[0, 0].tolist() == [0, 0, 255], "written as a red PNG"


def test_png_of_masks() -> None:
    mask = np.zeros((30, 40), dtype=bool)
    mask[5:10, 7:20] = True
    assert np.array_equal(decode_png(encode_png(mask)) != 0, mask)
    with pytest.raises(PerceptionError):
        encode_png(np.zeros((4, 4), dtype=np.float32))
    with pytest.raises(PerceptionError):
        decode_png(b"not a png")


def test_every_object_gets_its_own_letter_and_colour_without_overlapping_labels() -> None:
    from moka_rt.perception import draw_object_marks, layout_object_marks
    from moka_rt.perception.marks import OBJECT_COLORS

    names = ["drawer", "cabinet", "can", "banana"]
    points = [crowded(5, (150 + 110 * i, 240), 40, seed=i) for i in range(len(names))]
    objects = list(zip(names, points, strict=True))
    image, markset = draw_object_marks(scene(), objects, GRID)
    labels = [m.label for m in markset.marks]
    assert labels == [f"{letter}{i}" for letter in "PQRS" for i in range(1, 6)]
    assert [m.object for m in markset.marks] == [n for n in names for _ in range(5)]
    layout = layout_object_marks(GRID, objects)
    assert [p.color for p in layout.placed[::5]] == list(OBJECT_COLORS[:4])
    for a, b in itertools.combinations(layout.placed, 2):
        assert not boxes_overlap(a.label_box, b.label_box), (a.mark.label, b.mark.label)
    # The first two objects look as the hierarchy's grasped and unattached objects do.
    assert layout.placed[0].color == GRASPED_COLOR and layout.placed[5].color == UNATTACHED_COLOR
    assert image.shape == (H, W, 3)


def test_more_objects_than_letters_is_a_clear_error() -> None:
    from moka_rt.perception import layout_object_marks
    from moka_rt.perception.marks import OBJECT_PREFIXES

    objects = [(f"thing{i}", np.array([[10 + i, 10]])) for i in range(len(OBJECT_PREFIXES) + 1)]
    with pytest.raises(MarkError, match="at most"):
        layout_object_marks(GRID, objects)


@pytest.mark.parametrize("dtype", [bool, np.uint8])
def test_a_mask_box_holds_every_pixel_of_the_mask_and_no_more(dtype) -> None:
    from moka_rt.perception.annotate import mask_box

    rng = np.random.default_rng(3)
    for _ in range(50):
        mask = np.zeros((H, W), dtype=dtype)
        for _ in range(int(rng.integers(1, 4))):
            x, y = int(rng.integers(0, W)), int(rng.integers(0, H))
            mask[y : y + int(rng.integers(1, 60)), x : x + int(rng.integers(1, 60))] = 1
        ys, xs = np.nonzero(mask)
        assert mask_box(mask) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    corners = np.zeros((H, W), dtype=dtype)
    corners[0, 0] = corners[H - 1, W - 1] = 1
    assert mask_box(corners) == (0, 0, W, H)
    with pytest.raises(MarkError, match="empty"):
        mask_box(np.zeros((H, W), dtype=dtype))
