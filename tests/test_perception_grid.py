"""The waypoint grid: chess-style names against known pixels, boxes that tile the image exactly,
and errors that list the valid tiles."""

from __future__ import annotations

import numpy as np
import pytest

from moka_rt import msgs
from moka_rt.perception import GridError, TileGrid, TileNameError


def test_corners_of_the_default_grid() -> None:
    grid = TileGrid(640, 480)
    assert grid.tile_at(0, 479) == "a1"
    assert grid.tile_at(639, 0) == "e5"
    assert grid.tile_at(0, 0) == "a5"
    assert grid.tile_at(639, 479) == "e1"
    assert grid.tile_at(320, 240) == "c3"


def test_known_boxes() -> None:
    grid = TileGrid(640, 480)
    assert grid.box("a1") == (0, 384, 128, 480)
    assert grid.box("e5") == (512, 0, 640, 96)
    assert grid.box("b4") == (128, 96, 256, 192)
    assert grid.centre("c3") == (319, 239)


@pytest.mark.parametrize(
    ("width", "height", "rows", "cols"),
    [(640, 480, 5, 5), (1280, 720, 5, 5), (333, 101, 5, 5), (640, 480, 3, 4), (50, 37, 7, 9)],
)
def test_boxes_tile_the_image_and_agree_with_tile_at(
    width: int, height: int, rows: int, cols: int
) -> None:
    grid = TileGrid(width, height, rows=rows, cols=cols)
    assert len(grid.names) == rows * cols
    cover = np.zeros((height, width), dtype=int)
    for name in grid.names:
        x0, y0, x1, y1 = grid.box(name)
        assert x1 > x0 and y1 > y0
        cover[y0:y1, x0:x1] += 1
        for x, y in [(x0, y0), (x1 - 1, y1 - 1), grid.centre(name)]:
            assert grid.tile_at(x, y) == name
    assert (cover == 1).all(), "tiles cover every pixel exactly once"


def test_non_square_grid_naming() -> None:
    grid = TileGrid(400, 300, rows=3, cols=4)
    assert grid.tile_at(0, 299) == "a1"
    assert grid.tile_at(399, 0) == "d3"
    assert grid.tile_at(150, 150) == "b2"
    assert grid.names[:5] == ("a1", "b1", "c1", "d1", "a2")


def test_columns_go_left_to_right_rows_bottom_to_top() -> None:
    grid = TileGrid(500, 500)
    assert [grid.tile_at(x, 499) for x in (50, 150, 250, 350, 450)] == [
        "a1",
        "b1",
        "c1",
        "d1",
        "e1",
    ]
    assert [grid.tile_at(0, y) for y in (450, 350, 250, 150, 50)] == ["a1", "a2", "a3", "a4", "a5"]


@pytest.mark.parametrize("bad", ["f1", "a6", "a0", "z9", "", "a", "1a", "a01", "aa1"])
def test_bad_tile_names_list_the_valid_range(bad: str) -> None:
    with pytest.raises(TileNameError, match=r"valid tiles are a1\.\.e5"):
        TileGrid(640, 480).box(bad)


def test_upper_case_names_are_accepted() -> None:
    assert TileGrid(640, 480).box("C3") == TileGrid(640, 480).box("c3")


def test_pixels_outside_raise() -> None:
    grid = TileGrid(640, 480)
    for x, y in [(-1, 0), (640, 0), (0, 480)]:
        with pytest.raises(GridError, match="outside the 640x480 image"):
            grid.tile_at(x, y)


def test_bad_grid_sizes_raise() -> None:
    with pytest.raises(GridError):
        TileGrid(640, 480, rows=0)
    with pytest.raises(GridError):
        TileGrid(640, 480, cols=27)
    with pytest.raises(GridError):
        TileGrid(3, 480, cols=5)


def test_sample_pixel_stays_inside_and_is_seeded() -> None:
    grid = TileGrid(640, 480)
    rng = np.random.default_rng(3)
    samples = [grid.sample_pixel("d2", rng) for _ in range(500)]
    assert all(grid.tile_at(x, y) == "d2" for x, y in samples)
    assert len(set(samples)) > 100
    again = np.random.default_rng(3)
    assert samples[:10] == [grid.sample_pixel("d2", again) for _ in range(10)]


def test_tiles_as_messages() -> None:
    tiles = TileGrid(640, 480).tiles()
    assert len(tiles) == 25
    assert tiles[0] == msgs.Tile("a1", 0, 384, 128, 480)
