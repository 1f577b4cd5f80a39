"""Drawing primitives shared by the marks and the affordance pictures: sizes that scale with the
image, outlined text that reads on any background, and the waypoint grid overlay.

Text is rendered once per (text, size) into an alpha sprite with a dilated halo, so a label's
drawn extent is known exactly before it is placed, and the look does not depend on how the
installed OpenCV interprets text thickness.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from moka_rt.perception.grid import TileGrid

Color = tuple[int, int, int]
"""An RGB colour, 0..255 per channel."""

Box = tuple[int, int, int, int]
"""A pixel box ``(x0, y0, x1, y1)``, ``x1``/``y1`` exclusive."""

WHITE: Color = (255, 255, 255)
BLACK: Color = (0, 0, 0)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Style:
    """Sizes in pixels for one image size; build with :meth:`for_image`."""

    dot_radius: int
    label_scale: float
    label_thickness: int
    halo: int
    """Outline width around text."""
    label_gap: int
    """Distance between a dot's edge and its label."""
    tile_scale: float
    tile_thickness: int
    line_thickness: int
    grid_alpha: float = 0.55

    @classmethod
    def for_image(cls, width: int, height: int) -> Style:
        """Sizes for a ``width`` x ``height`` image; 640 x 480 is the reference."""
        s = min(width, height) / 480.0
        return cls(
            dot_radius=max(2, round(5 * s)),
            label_scale=0.6 * s,
            label_thickness=max(1, round(2 * s)),
            halo=max(1, round(2 * s)),
            label_gap=max(1, round(2 * s)),
            tile_scale=0.4 * s,
            tile_thickness=1,
            line_thickness=max(1, round(s)),
        )


@dataclass(frozen=True)
class Sprite:
    """Rendered text: per-pixel alpha of the glyphs and of their halo, same shape."""

    text_alpha: np.ndarray
    halo_alpha: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.text_alpha.shape[1], self.text_alpha.shape[0]


def halo_color(color: Color) -> Color:
    """A dark outline for light text and a light one for dark text."""
    luminance = 0.2126 * color[0] + 0.7152 * color[1] + 0.0722 * color[2]
    return BLACK if luminance >= 128 else WHITE


@lru_cache(maxsize=1024)
def text_sprite(text: str, scale: float, thickness: int, halo: int) -> Sprite:
    """``text`` rendered at ``scale`` with a ``halo``-pixel outline, cropped to its extent."""
    (w, h), baseline = cv2.getTextSize(text, _FONT, scale, thickness)
    pad = halo + thickness + 2
    canvas = np.zeros((h + baseline + 2 * pad, w + 2 * pad), dtype=np.uint8)
    cv2.putText(canvas, text, (pad, pad + h), _FONT, scale, 255, thickness, cv2.LINE_AA)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * halo + 1, 2 * halo + 1))
    halo_mask = cv2.dilate(canvas, kernel)
    ys, xs = np.nonzero(halo_mask)
    crop = np.s_[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
    text_alpha = canvas[crop].astype(np.float32) / 255.0
    halo_alpha = halo_mask[crop].astype(np.float32) / 255.0
    text_alpha.setflags(write=False)
    halo_alpha.setflags(write=False)
    return Sprite(text_alpha, halo_alpha)


def paste_sprite(
    image: np.ndarray, sprite: Sprite, x0: int, y0: int, color: Color, outline: Color
) -> None:
    """Blend ``sprite`` into ``image`` (in place) with its top-left corner at ``(x0, y0)``;
    whatever falls outside the image is clipped."""
    w, h = sprite.size
    ix0, iy0 = max(x0, 0), max(y0, 0)
    ix1, iy1 = min(x0 + w, image.shape[1]), min(y0 + h, image.shape[0])
    if ix0 >= ix1 or iy0 >= iy1:
        return
    sub = np.s_[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0]
    region = image[iy0:iy1, ix0:ix1].astype(np.float32)
    halo = sprite.halo_alpha[sub][..., None]
    text = sprite.text_alpha[sub][..., None]
    region = region * (1.0 - halo) + np.float32(outline) * halo
    region = region * (1.0 - text) + np.float32(color) * text
    image[iy0:iy1, ix0:ix1] = np.rint(region).astype(np.uint8)


def draw_text(
    image: np.ndarray,
    text: str,
    x0: int,
    y0: int,
    scale: float,
    thickness: int,
    halo: int,
    color: Color,
) -> Box:
    """Outlined ``text`` with its top-left at ``(x0, y0)``; returns the drawn box."""
    sprite = text_sprite(text, scale, thickness, halo)
    paste_sprite(image, sprite, x0, y0, color, halo_color(color))
    w, h = sprite.size
    return x0, y0, x0 + w, y0 + h


@lru_cache(maxsize=64)
def tile_label_boxes(grid: TileGrid, style: Style) -> dict[str, Box]:
    """Where each tile's name goes: just inside the tile's top-left corner."""
    boxes = {}
    inset = style.line_thickness + 1
    for name in grid.names:
        x0, y0, _, _ = grid.box(name)
        w, h = text_sprite(name, style.tile_scale, style.tile_thickness, 1).size
        boxes[name] = (x0 + inset, y0 + inset, x0 + inset + w, y0 + inset + h)
    return boxes


def draw_grid(image: np.ndarray, grid: TileGrid, style: Style) -> None:
    """The grid's lines (two-tone, semi-transparent) and tile names (outlined), in place."""
    overlay = image.copy()
    for x in grid.x_edges[1:-1]:
        cv2.line(overlay, (x, 0), (x, grid.height - 1), BLACK, style.line_thickness + 2)
        cv2.line(overlay, (x, 0), (x, grid.height - 1), WHITE, style.line_thickness)
    for y in grid.y_edges[1:-1]:
        cv2.line(overlay, (0, y), (grid.width - 1, y), BLACK, style.line_thickness + 2)
        cv2.line(overlay, (0, y), (grid.width - 1, y), WHITE, style.line_thickness)
    cv2.addWeighted(overlay, style.grid_alpha, image, 1.0 - style.grid_alpha, 0.0, dst=image)
    for name, (x0, y0, _, _) in tile_label_boxes(grid, style).items():
        sprite = text_sprite(name, style.tile_scale, style.tile_thickness, 1)
        paste_sprite(image, sprite, x0, y0, WHITE, BLACK)
