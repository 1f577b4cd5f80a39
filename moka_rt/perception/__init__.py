"""The pure perception library: keypoints on masks, the waypoint grid, marks drawn on the image,
lifting pixels to 3D, and the segmenter backends (DESIGN.md section 1 steps 3, 4 and 6)."""

from moka_rt.perception.affordance import draw_affordance
from moka_rt.perception.errors import (
    DepthMissingError,
    GridError,
    LiftingError,
    MarkError,
    MaskTooSmallError,
    ObjectNotFoundError,
    PerceptionError,
    SegmenterError,
    SegmenterTimeoutError,
    TileNameError,
)
from moka_rt.perception.grid import TileGrid
from moka_rt.perception.keypoints import clean_mask, propose_keypoints
from moka_rt.perception.lifting import (
    HEIGHT_MODES,
    deproject,
    nearest_valid_depth,
    project,
    waypoint_from_tile,
)
from moka_rt.perception.marks import (
    MarkLayout,
    draw_marks,
    draw_object_marks,
    layout_marks,
    layout_object_marks,
)
from moka_rt.perception.png import decode_png, encode_png
from moka_rt.perception.segmenter import HttpSegmenter, Segmenter, SegmentMask, SimSegmenter

__all__ = [
    "HEIGHT_MODES",
    "DepthMissingError",
    "GridError",
    "HttpSegmenter",
    "LiftingError",
    "MarkError",
    "MarkLayout",
    "MaskTooSmallError",
    "ObjectNotFoundError",
    "PerceptionError",
    "SegmentMask",
    "Segmenter",
    "SegmenterError",
    "SegmenterTimeoutError",
    "SimSegmenter",
    "TileGrid",
    "TileNameError",
    "clean_mask",
    "decode_png",
    "deproject",
    "draw_affordance",
    "draw_marks",
    "draw_object_marks",
    "encode_png",
    "layout_marks",
    "layout_object_marks",
    "nearest_valid_depth",
    "project",
    "propose_keypoints",
    "waypoint_from_tile",
]
