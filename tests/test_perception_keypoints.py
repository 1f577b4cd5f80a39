"""Keypoint proposal on synthetic masks: centre inside, points on the mask and spread out,
deterministic, clear errors for masks too small to use."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from moka_rt.perception import MaskTooSmallError, PerceptionError, clean_mask, propose_keypoints

H, W = 240, 320


def blank() -> np.ndarray:
    return np.zeros((H, W), dtype=np.uint8)


def disc() -> np.ndarray:
    return cv2.circle(blank(), (160, 120), 40, 1, -1)


def ring() -> np.ndarray:
    return cv2.circle(cv2.circle(blank(), (160, 120), 60, 1, -1), (160, 120), 40, 0, -1)


def l_shape() -> np.ndarray:
    mask = cv2.rectangle(blank(), (60, 40), (90, 200), 1, -1)
    return cv2.rectangle(mask, (60, 170), (250, 200), 1, -1)


def thin_bar() -> np.ndarray:
    # A 2 cm broom handle seen from about 1 m: 9 px wide, diagonal.
    return cv2.line(blank(), (40, 200), (280, 60), 1, 9)


def crescent() -> np.ndarray:
    return cv2.circle(cv2.circle(blank(), (160, 120), 70, 1, -1), (190, 120), 60, 0, -1)


def two_blobs() -> np.ndarray:
    return cv2.circle(cv2.circle(blank(), (90, 120), 50, 1, -1), (260, 120), 25, 1, -1)


def border_cut() -> np.ndarray:
    return cv2.circle(blank(), (10, 120), 60, 1, -1)


SHAPES = {
    "disc": disc,
    "ring": ring,
    "L": l_shape,
    "thin_bar": thin_bar,
    "crescent": crescent,
    "two_blobs": two_blobs,
    "border_cut": border_cut,
}

# Smallest distance between boundary points, as a fraction of the shape's diameter. Farthest
# point sampling is within a factor 2 of the best spread: 5 points on a circle get 0.38 (best
# 0.59); on a bar, the centre takes the middle and 6 points share one length (best 0.2).
SPREAD = {"L": 0.2, "thin_bar": 0.15}


def contour_diameter(mask: np.ndarray) -> float:
    hull = cv2.convexHull(cv2.findNonZero(mask.astype(np.uint8))).reshape(-1, 2).astype(float)
    return float(np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2)))


def min_pairwise(points: np.ndarray) -> float:
    d = np.linalg.norm(points[:, None].astype(float) - points[None].astype(float), axis=2)
    return float(d[np.triu_indices(len(points), 1)].min())


def assert_good_keypoints(mask: np.ndarray, points: np.ndarray, spread: float) -> None:
    cleaned = clean_mask(mask)
    assert points.shape == (6, 2)
    assert np.issubdtype(points.dtype, np.integer)
    xs, ys = points[:, 0], points[:, 1]
    assert cleaned[ys, xs].all(), "every keypoint lies on the cleaned mask"
    depth = cv2.distanceTransform(
        np.pad(cleaned, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )[1:-1, 1:-1]
    assert depth[ys[0], xs[0]] >= 0.85 * depth.max() - 1, "centre is deep inside the mask"
    assert min_pairwise(points[1:]) >= spread * contour_diameter(cleaned)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_keypoints_inside_and_spread(name: str) -> None:
    mask = SHAPES[name]()
    points = propose_keypoints(mask)
    assert mask[points[:, 1], points[:, 0]].all()
    assert_good_keypoints(mask, points, spread=SPREAD.get(name, 0.3))


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_same_input_same_output(name: str) -> None:
    mask = SHAPES[name]()
    assert np.array_equal(propose_keypoints(mask), propose_keypoints(mask.copy().astype(bool)))


def test_ring_centre_is_on_the_ring_not_in_the_hole() -> None:
    cx, cy = propose_keypoints(ring())[0]
    assert 40 < np.hypot(cx - 160, cy - 120) < 60


def test_l_shape_centre_is_inside_although_the_mean_is_not() -> None:
    mask = l_shape()
    ys, xs = np.nonzero(mask)
    assert not mask[round(ys.mean()), round(xs.mean())]
    cx, cy = propose_keypoints(mask)[0]
    assert mask[cy, cx]


def test_thin_bar_centre_is_near_the_middle() -> None:
    cx, cy = propose_keypoints(thin_bar())[0]
    assert np.hypot(cx - 160, cy - 130) < 20


def test_largest_blob_is_chosen() -> None:
    points = propose_keypoints(two_blobs())
    assert (np.hypot(points[:, 0] - 90, points[:, 1] - 120) <= 51).all()


def test_border_cut_mask_keeps_points_off_the_image_edge() -> None:
    points = propose_keypoints(border_cut())
    assert points[0, 0] > 10, "the centre is not pushed onto the image edge"
    assert (points[1:, 0] > 0).all(), "boundary points come from the object's own outline"


def test_holes_and_specks_are_cleaned() -> None:
    rng = np.random.default_rng(0)
    mask = disc()
    for x, y in [(150, 110), (170, 130), (160, 100)]:
        mask[y : y + 3, x : x + 3] = 0
    specks = rng.integers([0, 0], [W, H], size=(300, 2))
    mask[specks[:, 1], specks[:, 0]] = 1
    cleaned = clean_mask(mask)
    assert np.array_equal(cleaned, disc().astype(bool))
    points = propose_keypoints(mask)
    assert np.array_equal(points, propose_keypoints(disc()))
    assert_good_keypoints(mask, points, spread=0.2)


def test_bigger_holes_stay_open() -> None:
    assert not clean_mask(ring())[120, 160]


def test_number_of_boundary_points() -> None:
    assert propose_keypoints(disc(), 0).shape == (1, 2)
    assert propose_keypoints(disc(), 9).shape == (10, 2)
    with pytest.raises(PerceptionError, match="num_boundary"):
        propose_keypoints(disc(), -1)


def test_empty_mask_raises() -> None:
    with pytest.raises(MaskTooSmallError, match=r"empty.*at least 50 px"):
        propose_keypoints(blank())


def test_tiny_mask_raises_with_area_and_minimum() -> None:
    mask = blank()
    mask[100:105, 100:105] = 1
    with pytest.raises(MaskTooSmallError, match=r"25 px.*at least 50 px") as info:
        propose_keypoints(mask)
    assert (info.value.area, info.value.min_area) == (25, 50)
    assert propose_keypoints(mask, 3, min_area=20).shape == (4, 2)


def test_specks_only_raise() -> None:
    mask = blank()
    mask[::7, ::7] = 1
    with pytest.raises(MaskTooSmallError):
        propose_keypoints(mask)


def test_non_2d_mask_raises() -> None:
    with pytest.raises(PerceptionError, match="2-D"):
        propose_keypoints(np.ones((10, 10, 3), dtype=np.uint8))


@st.composite
def random_shapes(draw: st.DrawFn) -> np.ndarray:
    mask = blank()
    for _ in range(draw(st.integers(1, 4))):
        centre = (draw(st.integers(0, W - 1)), draw(st.integers(0, H - 1)))
        axes = (draw(st.integers(8, 90)), draw(st.integers(4, 60)))
        angle = draw(st.integers(0, 179))
        cv2.ellipse(mask, centre, axes, angle, 0, 360, 1, -1)
    return mask


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_shapes())
def test_random_shapes(mask: np.ndarray) -> None:
    assume(np.count_nonzero(mask) >= 400)
    points = propose_keypoints(mask)
    assert np.array_equal(points, propose_keypoints(mask))
    assert_good_keypoints(mask, points, spread=0.12)


def _open_box(filler: bool) -> tuple[np.ndarray, np.ndarray]:
    """A box seen from above: a wide near wall (rows 10-45) in front of its floor (rows 45-70,
    2.5 cm deeper than the rim), walls 4 px thick around the floor; a filler may cover the
    floor's lower half at rim height."""
    mask = np.zeros((100, 120), bool)
    mask[10:74, 30:90] = True
    depth = np.full(mask.shape, 1.0)
    depth[mask] = 0.80
    depth[45:70, 34:86] = 0.825
    if filler:
        depth[58:70, 34:86] = 0.81
    return mask, depth


@pytest.mark.parametrize("filler", [False, True])
def test_a_containers_centre_goes_on_its_floor(filler):
    mask, depth = _open_box(filler)
    plain = propose_keypoints(mask, 5)
    with_depth = propose_keypoints(mask, 5, depth=depth)
    x, y = with_depth[0]
    floor_rows = (45, 58) if filler else (45, 70)
    assert floor_rows[0] <= y < floor_rows[1] and 34 <= x < 86
    assert depth[y, x] == pytest.approx(0.825)
    # Without depth the centre is the whole mask's deepest pixel, on the near wall here.
    assert depth[plain[0][1], plain[0][0]] == pytest.approx(0.80)


def test_a_solid_object_or_an_open_recess_keeps_its_centre():
    mask, depth = _open_box(False)
    solid = np.where(mask, 0.80, 1.0)
    assert np.array_equal(propose_keypoints(mask, 5), propose_keypoints(mask, 5, depth=solid))
    # A lower part reaching the outline (a laptop's base before its lid) is no floor.
    step = depth.copy()
    step[45:74, 30:90] = 0.825
    assert np.array_equal(propose_keypoints(mask, 5), propose_keypoints(mask, 5, depth=step))


def test_depth_must_match_the_mask():
    mask, depth = _open_box(False)
    with pytest.raises(PerceptionError, match="does not match"):
        propose_keypoints(mask, 5, depth=depth[:50])


def test_something_lying_in_a_container_is_not_its_floor():
    # Bits of filler over the floor's left: small holes in the box's mask, which the cleaning
    # fills; they lie deep enough to pass for floor.
    mask, depth = _open_box(False)
    for row in range(48, 67, 6):
        for col in range(37, 64, 6):
            mask[row : row + 3, col : col + 3] = False
            depth[row : row + 3, col : col + 3] = 0.82
    x, y = propose_keypoints(mask, 5, depth=depth)[0]
    assert 45 <= y < 70 and x >= 68
