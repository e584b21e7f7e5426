"""Calibration targets the operator lays on the table: a printed checkerboard on a thin board.

A target is named like an object (`board:checker9x6_20mm`: 9 × 6 inner corners, 20 mm
squares) so the operator places it like any other object; the robot and the simulator read
the same geometry from the name.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError

_CHECKER_KEY = re.compile(r"^checker(\d+)x(\d+)_(\d+(?:\.\d+)?)mm$")


@dataclass(frozen=True, kw_only=True)
class Checkerboard:
    """A printed checkerboard of inner_cols × inner_rows corners on a thin board.

    Board frame: origin at the centre of the printed top face, x along the rows of corners
    (inner_cols of them), y along the columns, z up out of the print. Square (i, j), i along
    x, j along y, counted from the -x -y corner of the squares, is black when i + j is even.
    """

    inner_cols: int = 9
    inner_rows: int = 6
    square_m: float = 0.020
    margin_m: float = 0.020  # white paper around the squares (the detector needs a border)
    thickness_m: float = 0.003

    def __post_init__(self) -> None:
        if not (3 <= self.inner_cols <= 30 and 3 <= self.inner_rows <= 30):
            raise ConfigError(
                f"a checkerboard needs 3 to 30 inner corners per side, got "
                f"{self.inner_cols}x{self.inner_rows}"
            )
        if (self.inner_cols + self.inner_rows) % 2 == 0:
            raise ConfigError(
                f"a {self.inner_cols}x{self.inner_rows} checkerboard looks the same turned half "
                "way round; one side needs an odd and the other an even number of corners"
            )
        if not 0.002 <= self.square_m <= 0.1:
            raise ConfigError(f"checkerboard squares must be 2 to 100 mm, got {self.square_m} m")

    @property
    def name(self) -> str:
        """The object name the operator is asked to place (`board:checker9x6_20mm`)."""
        return f"board:checker{self.inner_cols}x{self.inner_rows}_{self.square_m * 1000:g}mm"

    @property
    def squares(self) -> tuple[int, int]:
        """Squares along x and y."""
        return self.inner_cols + 1, self.inner_rows + 1

    @property
    def size_m(self) -> tuple[float, float]:
        """The board's outline (x, y), squares and margin."""
        nx, ny = self.squares
        return nx * self.square_m + 2 * self.margin_m, ny * self.square_m + 2 * self.margin_m

    def corners_m(self) -> NDArray[np.float64]:
        """Inner corners (inner_rows * inner_cols, 3) in the board frame, row by row."""
        cols = (np.arange(self.inner_cols) - (self.inner_cols - 1) / 2.0) * self.square_m
        rows = (np.arange(self.inner_rows) - (self.inner_rows - 1) / 2.0) * self.square_m
        x, y = np.meshgrid(cols, rows)
        return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def checkerboard_of(name: str) -> Checkerboard:
    """The checkerboard named `board:checker<cols>x<rows>_<square>mm` (or just its key)."""
    key = name.split(":", 1)[1] if name.startswith("board:") else name
    match = _CHECKER_KEY.match(key)
    if match is None:
        raise ConfigError(
            f"calibration target {name!r} must look like board:checker9x6_20mm "
            "(inner corners across x down, square side in mm)"
        )
    return Checkerboard(
        inner_cols=int(match.group(1)),
        inner_rows=int(match.group(2)),
        square_m=float(match.group(3)) / 1000.0,
    )


_BOX_KEY = re.compile(r"^box:(\d+(?:\.\d+)?)x(\d+(?:\.\d+)?)x(\d+(?:\.\d+)?)$")


def box_size_of(name: str) -> tuple[float, float, float] | None:
    """(x, y, z) in metres of a `box:WxDxH` target (millimetres in the name); None when the
    target is not a box of known size."""
    match = _BOX_KEY.match(name)
    if match is None:
        return None
    x, y, z = (float(match.group(i)) / 1000.0 for i in (1, 2, 3))
    return x, y, z
