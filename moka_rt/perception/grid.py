"""The waypoint grid drawn over the image (DESIGN.md section 1 step 4).

Tiles are named chess-style: columns ``a..`` from left to right, rows ``1..`` from bottom to top,
so on the default 5 x 5 grid the bottom-left tile is ``a1`` and the top-right tile ``e5``. Tile
edges are integer pixels computed once, and :meth:`TileGrid.tile_at` agrees with
:meth:`TileGrid.box` for every pixel.
"""

from __future__ import annotations

import string
from dataclasses import dataclass, field

import numpy as np

from moka_rt import msgs
from moka_rt.perception.errors import GridError, TileNameError

_COLUMN_LETTERS = string.ascii_lowercase


@dataclass(frozen=True)
class TileGrid:
    """A ``rows`` x ``cols`` grid over a ``width`` x ``height`` image."""

    width: int
    height: int
    rows: int = 5
    cols: int = 5
    x_edges: tuple[int, ...] = field(init=False, repr=False, compare=False)
    """Column edges in pixels, ``cols + 1`` of them from 0 to ``width``."""
    y_edges: tuple[int, ...] = field(init=False, repr=False, compare=False)
    """Row edges in pixels from the top, ``rows + 1`` of them from 0 to ``height``."""

    def __post_init__(self) -> None:
        if not 1 <= self.cols <= len(_COLUMN_LETTERS):
            raise GridError(f"cols must be 1..{len(_COLUMN_LETTERS)}, got {self.cols}")
        if self.rows < 1:
            raise GridError(f"rows must be >= 1, got {self.rows}")
        if self.width < self.cols or self.height < self.rows:
            raise GridError(
                f"a {self.width}x{self.height} image cannot hold {self.cols} columns and "
                f"{self.rows} rows of at least one pixel"
            )
        # Edge i is ceil(i * size / n): pixel x lies in column floor(x * cols / width).
        x_edges = tuple(-(-i * self.width // self.cols) for i in range(self.cols + 1))
        y_edges = tuple(-(-i * self.height // self.rows) for i in range(self.rows + 1))
        object.__setattr__(self, "x_edges", x_edges)
        object.__setattr__(self, "y_edges", y_edges)

    @property
    def names(self) -> tuple[str, ...]:
        """Every tile name, row by row from the bottom (``a1, b1, .., a2, ..``)."""
        return tuple(
            f"{_COLUMN_LETTERS[col]}{row}"
            for row in range(1, self.rows + 1)
            for col in range(self.cols)
        )

    def tile_at(self, x: int, y: int) -> str:
        """The name of the tile holding pixel ``(x, y)`` (x right, y down)."""
        if not (0 <= x < self.width and 0 <= y < self.height):
            raise GridError(
                f"pixel ({x}, {y}) is outside the {self.width}x{self.height} image "
                f"(x in 0..{self.width - 1}, y in 0..{self.height - 1})"
            )
        col = int(x) * self.cols // self.width
        row_from_top = int(y) * self.rows // self.height
        return f"{_COLUMN_LETTERS[col]}{self.rows - row_from_top}"

    def box(self, name: str) -> tuple[int, int, int, int]:
        """Pixel box ``(x0, y0, x1, y1)`` of tile ``name``, ``x1``/``y1`` exclusive."""
        col, row_from_top = self._parse(name)
        return (
            self.x_edges[col],
            self.y_edges[row_from_top],
            self.x_edges[col + 1],
            self.y_edges[row_from_top + 1],
        )

    def centre(self, name: str) -> tuple[int, int]:
        """The pixel at the middle of tile ``name``."""
        x0, y0, x1, y1 = self.box(name)
        return (x0 + x1 - 1) // 2, (y0 + y1 - 1) // 2

    def sample_pixel(self, name: str, rng: np.random.Generator) -> tuple[int, int]:
        """A pixel drawn uniformly inside tile ``name``."""
        x0, y0, x1, y1 = self.box(name)
        return int(rng.integers(x0, x1)), int(rng.integers(y0, y1))

    def tiles(self) -> list[msgs.Tile]:
        """Every tile as a wire :class:`msgs.Tile`, in :attr:`names` order."""
        return [msgs.Tile(name, *self.box(name)) for name in self.names]

    def _parse(self, name: str) -> tuple[int, int]:
        """Column index (from the left) and row index (from the top) of tile ``name``."""
        letter, digits = name[:1].lower(), name[1:]
        col = _COLUMN_LETTERS.find(letter) if letter else -1
        row = int(digits) if digits.isdigit() and not digits.startswith("0") else 0
        if not (0 <= col < self.cols and 1 <= row <= self.rows):
            last = f"{_COLUMN_LETTERS[self.cols - 1]}{self.rows}"
            raise TileNameError(
                f"no tile {name!r} on the {self.cols}x{self.rows} grid; valid tiles are "
                f"a1..{last} (columns a..{_COLUMN_LETTERS[self.cols - 1]}, "
                f"rows 1..{self.rows})"
            )
        return col, self.rows - row
