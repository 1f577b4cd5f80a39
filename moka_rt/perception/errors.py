"""Errors of the perception library: one base, :class:`PerceptionError`, with specific subclasses
whose messages say what was found and what was expected."""

from __future__ import annotations


class PerceptionError(Exception):
    """Base of every error raised by :mod:`moka_rt.perception`."""


class MaskTooSmallError(PerceptionError):
    """A mask is empty, or too small after cleaning, to propose keypoints on."""

    def __init__(self, area: int, min_area: int, detail: str = "") -> None:
        self.area = area
        self.min_area = min_area
        what = "mask is empty" if area == 0 else f"mask area is {area} px"
        suffix = f" ({detail})" if detail else ""
        super().__init__(f"{what}; need at least {min_area} px{suffix}")


class GridError(PerceptionError):
    """A bad waypoint-grid argument: tile name, pixel or grid size."""


class TileNameError(GridError):
    """A tile name that is not on the grid."""


class MarkError(PerceptionError):
    """Bad marks input, or a label that was not drawn."""


class LiftingError(PerceptionError):
    """A pixel could not be lifted to 3D, or a lifting argument is invalid."""


class DepthMissingError(LiftingError):
    """No valid depth (finite and > 0) where it was searched."""


class SegmenterError(PerceptionError):
    """The segmenter failed: server unreachable, error reply, malformed reply, bad masks."""


class SegmenterTimeoutError(SegmenterError):
    """The segmenter did not answer within its timeout."""


class ObjectNotFoundError(SegmenterError):
    """A requested object name matched nothing (no mask, score 0 or an empty mask)."""

    def __init__(self, missing: list[str], found: list[str], source: str) -> None:
        self.missing = missing
        self.found = found
        names = ", ".join(repr(name) for name in missing)
        found_text = ", ".join(repr(name) for name in found) or "none"
        super().__init__(f"{source} found no object for {names}; objects found: {found_text}")
